// Engine data as VECTO (the EU's heavy-duty CO2 simulator) ships it: a fuel map .vmap of
// scattered points and a full-load and motoring curve .vfld.
//
// Both are VECTO CSV files (VectoCore/Utils/VectoCSVFile.cs): ',' between cells, '.' as the
// decimal mark, '#' starts a comment (a whole line, or the rest of a line), one header line,
// whitespace around cells ignored. Header names are compared after removing units in [...]
// and the characters '<' '>', ignoring case; VECTO takes the units as fixed (rpm, N*m, g/h, s)
// whatever the brackets say, and so does this reader. Blank lines, a UTF-8 byte-order mark and
// CRLF line ends are accepted. Extra columns (a .vmap's WHR power columns) are ignored.
//  .vmap columns: "engine speed [rpm], torque [Nm], fuel consumption [g/h]".
//  .vfld columns: "engine speed [rpm], full load torque [Nm], motoring torque [Nm]" and
//        optionally "PT1 [s]"; VECTO 2's names "n [U/min], Mfull [Nm], Mdrag [Nm], <PT1> [s]"
//        (the generic engines of VECTO 2.2 / 3.0) are accepted for the same columns.
// Where VECTO falls back to column positions for an unrecognised header, this reader rejects
// the file, naming the missing column: a guessed column order is too easy to get wrong.
#ifndef RPL_FLEET_SIM_VECTO_ENGINE_H_
#define RPL_FLEET_SIM_VECTO_ENGINE_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "fleet_sim/config.h"
#include "fleet_sim/engine.h"

namespace rpl::fleet_sim {

struct VectoFuelMapPoint {
  double rpm = 0, torque_nm = 0, fuel_g_per_h = 0;
  int line = 0;  // 1-based line in the file
};

struct VectoFullLoadPoint {
  double rpm = 0, full_load_nm = 0, motoring_nm = 0;
  double pt1_s = -1;  // -1: the file has no PT1 column
  int line = 0;
};

// Reads a .vmap. Every error is InvalidArgument "path:line: ..." (NotFound if the file cannot
// be opened): a missing column, a cell that is not a finite number, a row with the wrong
// number of cells, rpm <= 0, negative fuel, two points with the same (rpm, torque) (naming
// both lines), fewer than 3 points.
absl::StatusOr<std::vector<VectoFuelMapPoint>> ReadVectoFuelMap(const std::string& path);

// Reads a .vfld, sorted by speed as VECTO sorts it. Errors as above, and: fewer than 2 rows,
// two rows with the same speed, motoring torque > 0, full-load torque < 0 or not above the
// motoring torque, a negative PT1.
absl::StatusOr<std::vector<VectoFullLoadPoint>> ReadVectoFullLoad(const std::string& path);

// EngineModel::Load for engine.format "vecto": reads config.fuel_map (.vmap) and
// config.full_load (.vfld), resolved against the data directory, triangulates the map and
// builds the model (EngineModel::BuildVecto). Errors name the file (and the line where there
// is one).
absl::StatusOr<EngineModel> LoadVectoEngine(const EngineConfig& config);

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_VECTO_ENGINE_H_
