#include "fleet_sim/engine.h"

#include <cmath>
#include <fstream>
#include <iterator>
#include <numbers>
#include <random>

#include "common/csv.h"
#include "common/data_dir.h"
#include "fleet_sim/delaunay.h"
#include "fleet_sim/test_util.h"
#include "fleet_sim/vecto_engine.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

using ::testing::HasSubstr;

const EngineModel& Engine() {
  static const EngineModel* engine = [] {
    auto e = EngineModel::Load(EngineConfig());
    EXPECT_TRUE(e.ok()) << e.status();
    return new EngineModel(std::move(e).value());
  }();
  return *engine;
}

TEST(EngineTest, FuelRateRisesWithTorqueAtEverySpeedAfterTheRepair) {
  const EngineModel& e = Engine();
  for (double rpm = e.idle_rpm(); rpm <= e.governed_rpm(); rpm += 5.0) {
    const double t_mot = e.MotoringTorqueNm(rpm);
    const double t_max = e.MaxTorqueNm(rpm);
    EXPECT_EQ(e.FuelRateGPerS(rpm, t_mot), 0.0) << rpm;
    double prev = e.FuelRateGPerS(rpm, t_mot);
    for (double t = t_mot + 1.0; t <= t_max; t += 1.0) {
      double f = e.FuelRateGPerS(rpm, t);
      ASSERT_GT(f, prev) << "fuel does not rise at " << rpm << " rpm, " << t << " N*m";
      prev = f;
    }
  }
}

TEST(EngineTest, EveryGridColumnRisesStrictlyFromTheMotoringPoint) {
  const EngineModel& e = Engine();
  for (int i = 0; i < e.num_speeds(); ++i) {
    double rpm = e.grid_rpm(i);
    for (int j = 1; j < e.num_torques(); ++j) {
      double t = e.grid_torque_nm(j);
      if (t <= e.MotoringTorqueNm(rpm) + 20.0 || t > e.MaxTorqueNm(rpm) + 20.0) continue;
      EXPECT_GT(e.grid_fuel_g_per_s(i, j), e.grid_fuel_g_per_s(i, j - 1)) << rpm << " " << t;
    }
  }
}

TEST(EngineTest, CleanRegionKeepsTheSourceMapExceptTheDips) {
  const EngineModel& e = Engine();
  auto map = ReadNumericCsv(ResolveDataPath("engine/cat3126e_fuel_map.csv"),
                            {"rpm", "torque_nm", "fuel_g_per_s"});
  ASSERT_TRUE(map.ok());
  int identical = 0, compared = 0;
  for (const auto& row : map->rows) {
    double rpm = row[0], t = row[1];
    if (t < 101.0 || t > e.MaxTorqueNm(rpm)) continue;
    ++compared;
    double f = e.FuelRateGPerS(rpm, t);
    EXPECT_NEAR(f, row[2], 0.2) << rpm << " " << t;
    identical += std::abs(f - row[2]) < 2e-3;
  }
  EXPECT_GT(compared, 3000);
  EXPECT_GT(identical, compared * 9 / 10);
  EXPECT_GT(e.repair_report().dip_cells_changed, 0);
  EXPECT_LT(e.repair_report().max_dip_change_g_per_s, 0.2);
}

TEST(EngineTest, MotoringTorqueFollowsTheFmepModel) {
  const EngineModel& e = Engine();
  EngineConfig c;
  for (double rpm : {700.0, 1400.0, 2400.0}) {
    double sp = 2 * c.stroke_m * rpm / 60;
    double fmep_pa =
        1e3 * (c.fmep_c0_kpa + c.fmep_c1_kpa_per_mps * sp + c.fmep_c2_kpa_per_mps2 * sp * sp);
    double expected = -fmep_pa * c.displacement_l * 1e-3 / (4 * std::numbers::pi);
    EXPECT_NEAR(e.MotoringTorqueNm(rpm), expected, 0.5) << rpm;
  }
  // About 0.1 MPa at idle and 0.2 MPa at the governed speed, not ADVISOR's 1.0 MPa.
  EXPECT_NEAR(e.MotoringTorqueNm(700), -57, 3);
  EXPECT_NEAR(e.MotoringTorqueNm(2400), -128, 3);
}

TEST(EngineTest, FullLoadLimitsTheTorqueUsedForFuel) {
  const EngineModel& e = Engine();
  EXPECT_NEAR(e.MaxTorqueNm(1440), 1085, 2);
  EXPECT_NEAR(e.PeakTorqueNm(), 1085, 1);
  EXPECT_EQ(e.FuelRateGPerS(1440, 5000), e.FuelRateGPerS(1440, e.MaxTorqueNm(1440)));
}

TEST(EngineTest, IdleAndEfficiencyArePlausible) {
  const EngineModel& e = Engine();
  EXPECT_EQ(e.idle_rpm(), 700);
  EXPECT_EQ(e.governed_rpm(), 2400);
  EXPECT_GT(e.IdleFuelGPerS(), 0.1);
  EXPECT_LT(e.IdleFuelGPerS(), 0.5);
  const EngineRepairReport& r = e.repair_report();
  EXPECT_NEAR(r.min_bsfc_g_per_kwh, 203, 2);
  EXPECT_GT(r.willans_efficiency_min, 0.25);
  EXPECT_LT(r.willans_efficiency_max, 0.55);
}

TEST(EngineTest, GovernedSpeedBeyondTheMapIsRejected) {
  EngineConfig c;
  c.governed_rpm = 3000;
  auto e = EngineModel::Load(c);
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()), HasSubstr("engine.governed_rpm (3000)"));
}

TEST(EngineTest, MalformedMapNamesFileAndLine) {
  TempDir dir;
  EngineConfig c;
  c.fuel_map = dir.Write("map.csv", "rpm,torque_nm,fuel_g_per_s\n700,1,0.1\n700,21,x\n");
  auto e = EngineModel::Load(c);
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()), HasSubstr(c.fuel_map + ":3:"));
}

TEST(EngineTest, IncompleteGridIsRejected) {
  TempDir dir;
  EngineConfig c;
  c.fuel_map = dir.Write("map.csv",
                         "rpm,torque_nm,fuel_g_per_s\n700,1,0.1\n700,101,1\n700,201,2\n"
                         "900,1,0.1\n900,101,1\n");
  auto e = EngineModel::Load(c);
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()), HasSubstr("not a full grid"));
}

// Found by fuzz/engine_map_fuzz.cc (fuzz/corpus/engine_map/regression_torque_step_1e-9): a
// torque step of 1e-9 N*m made the row count overflow an int (undefined behaviour) on its way
// to an allocation of 10^11 rows per speed.
TEST(EngineTest, TooFineATorqueStepIsAnErrorNotAHugeGrid) {
  TempDir dir;
  EngineConfig c;
  c.fuel_map = dir.Write("map.csv",
                         "rpm,torque_nm,fuel_g_per_s\n699,100.999999999,1\n699,101,2\n"
                         "699,101.000000001,3\n2401,100.999999999,1\n2401,101,2\n"
                         "2401,101.000000001,3\n");
  auto e = EngineModel::Load(c);
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()), HasSubstr(c.fuel_map + ": torque step"));
  EXPECT_THAT(std::string(e.status().message()), HasSubstr("is too fine"));
}

TEST(EngineTest, MissingFullLoadFileIsNamed) {
  EngineConfig c;
  c.full_load = "/nonexistent/full_load.csv";
  auto e = EngineModel::Load(c);
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()), HasSubstr("/nonexistent/full_load.csv"));
}

// ---- VECTO engine data: triangulation, interpolation, the .vmap / .vfld readers ----

// n points uniform in [x0, x1] x [y0, y1] with z = f(x, y); fixed seed.
template <typename F>
std::vector<DelaunayMap::Point> RandomPoints(int n, double x0, double x1, double y0, double y1, F f,
                                             uint64_t seed = 7) {
  std::mt19937_64 rng(seed);
  auto uniform = [&rng] { return (rng() >> 11) * 0x1.0p-53; };
  std::vector<DelaunayMap::Point> p;
  for (int i = 0; i < n; ++i) {
    double x = x0 + uniform() * (x1 - x0), y = y0 + uniform() * (y1 - y0);
    p.push_back({x, y, f(x, y)});
  }
  return p;
}

double Wavy(double x, double y) { return std::sin(x / 300.0) * 1000.0 + y * y / 100.0; }

TEST(DelaunayTest, RandomPointsSatisfyTheEmptyCircumcircleProperty) {
  // Speeds against torques: very different ranges, as in an engine map.
  const auto points = RandomPoints(300, 500, 2500, -400, 2600, Wavy);
  auto map = DelaunayMap::Triangulate(points);
  ASSERT_TRUE(map.ok()) << map.status();
  // The property holds in the normalised coordinates the triangulation works in.
  double xmin = 1e300, xmax = -1e300, ymin = 1e300, ymax = -1e300;
  for (const auto& p : points) {
    xmin = std::min(xmin, p.x), xmax = std::max(xmax, p.x);
    ymin = std::min(ymin, p.y), ymax = std::max(ymax, p.y);
  }
  auto u = [&](int i) { return (points[i].x - xmin) / (xmax - xmin); };
  auto v = [&](int i) { return (points[i].y - ymin) / (ymax - ymin); };
  for (const auto& t : map->triangles()) {
    const double ax = u(t[0]), ay = v(t[0]), bx = u(t[1]), by = v(t[1]), cx = u(t[2]), cy = v(t[2]);
    const double d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by));
    ASSERT_GT(d, 0) << "triangle not counter-clockwise";
    const double ox = ((ax * ax + ay * ay) * (by - cy) + (bx * bx + by * by) * (cy - ay) +
                       (cx * cx + cy * cy) * (ay - by)) /
                      d;
    const double oy = ((ax * ax + ay * ay) * (cx - bx) + (bx * bx + by * by) * (ax - cx) +
                       (cx * cx + cy * cy) * (bx - ax)) /
                      d;
    const double r2 = (ax - ox) * (ax - ox) + (ay - oy) * (ay - oy);
    for (int i = 0; i < static_cast<int>(points.size()); ++i) {
      if (i == t[0] || i == t[1] || i == t[2]) continue;
      const double d2 = (u(i) - ox) * (u(i) - ox) + (v(i) - oy) * (v(i) - oy);
      ASSERT_GE(d2, r2 * (1 - 1e-9)) << "point " << i << " inside a circumcircle";
    }
  }
  // Euler: 2n - 2 - h triangles for n points, h of them on the hull; the hull is covered.
  EXPECT_EQ(map->triangles().size(), 2 * points.size() - 2 - map->hull().size());
  EXPECT_TRUE(map->CoversConvexHull());
}

TEST(DelaunayTest, InterpolationReproducesEveryInputPointExactly) {
  const auto points = RandomPoints(300, 500, 2500, -400, 2600, Wavy);
  auto map = DelaunayMap::Triangulate(points);
  ASSERT_TRUE(map.ok()) << map.status();
  for (const auto& p : points) {
    std::optional<double> z = map->Interpolate(p.x, p.y);
    ASSERT_TRUE(z.has_value());
    EXPECT_EQ(*z, p.z) << p.x << " " << p.y;
  }
}

TEST(DelaunayTest, InterpolationIsLinearInsideEachTriangle) {
  const auto points = RandomPoints(200, 500, 2500, -400, 2600, Wavy);
  auto map = DelaunayMap::Triangulate(points);
  ASSERT_TRUE(map.ok()) << map.status();
  std::mt19937_64 rng(11);
  auto uniform = [&rng] { return (rng() >> 11) * 0x1.0p-53; };
  for (const auto& t : map->triangles()) {
    for (int k = 0; k < 5; ++k) {
      double l1 = uniform(), l2 = uniform();
      if (l1 + l2 > 1) l1 = 1 - l1, l2 = 1 - l2;
      const double l0 = 1 - l1 - l2;
      const auto &a = points[t[0]], &b = points[t[1]], &c = points[t[2]];
      const double x = l0 * a.x + l1 * b.x + l2 * c.x, y = l0 * a.y + l1 * b.y + l2 * c.y;
      std::optional<double> z = map->Interpolate(x, y);
      ASSERT_TRUE(z.has_value());
      EXPECT_NEAR(*z, l0 * a.z + l1 * b.z + l2 * c.z, 1e-9 * 2000) << x << " " << y;
    }
  }
}

TEST(DelaunayTest, APlaneIsReproducedEverywhereInsideTheHull) {
  auto plane = [](double x, double y) { return 1500.0 + 3.5 * x + 21.0 * y; };
  const auto points = RandomPoints(150, 500, 2500, -400, 2600, plane);
  auto map = DelaunayMap::Triangulate(points);
  ASSERT_TRUE(map.ok()) << map.status();
  const auto queries = RandomPoints(5000, 500, 2500, -400, 2600, plane, 99);
  int inside = 0;
  for (const auto& q : queries) {
    std::optional<double> z = map->Interpolate(q.x, q.y);
    if (!z) continue;
    ++inside;
    EXPECT_NEAR(*z, q.z, 1e-9 * 60000) << q.x << " " << q.y;
  }
  EXPECT_GT(inside, 4500);
}

TEST(DelaunayTest, OutsideTheHullTheNearestEdgeIsExtendedAlongItsNormal) {
  // A square of 1000 rpm x 1000 N*m with z = x/1000 + y/1000 at its corners.
  auto z = [](double x, double y) { return x / 1000 + y / 1000; };
  std::vector<DelaunayMap::Point> p = {{1000, 0, z(1000, 0)},
                                       {2000, 0, z(2000, 0)},
                                       {2000, 1000, z(2000, 1000)},
                                       {1000, 1000, z(1000, 1000)}};
  auto map = DelaunayMap::Triangulate(p);
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_FALSE(map->Interpolate(3000, 250).has_value());
  // Beyond the edge x = 2000: the edge's value at the projection (2000, 250).
  EXPECT_DOUBLE_EQ(map->Evaluate(3000, 250), z(2000, 250));
  EXPECT_DOUBLE_EQ(map->Evaluate(1300, -3000), z(1300, 0));
  EXPECT_DOUBLE_EQ(map->Evaluate(1700, 1500), z(1700, 1000));
  // In the wedge beyond a corner: the corner's value.
  EXPECT_DOUBLE_EQ(map->Evaluate(3000, -1000), z(2000, 0));
  EXPECT_DOUBLE_EQ(map->Evaluate(500, 1100), z(1000, 1000));
  // Inside, Evaluate is the interpolation.
  EXPECT_DOUBLE_EQ(map->Evaluate(1500, 500), *map->Interpolate(1500, 500));
}

TEST(DelaunayTest, BadPointSetsAreErrors) {
  EXPECT_THAT(std::string(DelaunayMap::Triangulate({{0, 0, 1}, {1, 1, 1}}).status().message()),
              HasSubstr("at least 3 points"));
  EXPECT_THAT(std::string(DelaunayMap::Triangulate({{0, 0, 1}, {1, 1, 1}, {2, 2, 1}, {3, 3, 0}})
                              .status()
                              .message()),
              HasSubstr("all points lie on one line"));
  EXPECT_THAT(std::string(DelaunayMap::Triangulate({{0, 0, 1}, {1, 0, 1}, {0, 1, 1}, {1, 0, 2}})
                              .status()
                              .message()),
              HasSubstr("points 1 and 3 have the same (x, y)"));
}

EngineConfig VectoConfig() {
  EngineConfig c;
  c.format = "vecto";
  c.fuel_map = "engine/vecto_generic_40t_long_haul_truck.vmap";
  c.full_load = "engine/vecto_generic_40t_long_haul_truck.vfld";
  c.idle_rpm = 560;
  c.governed_rpm = 2100;
  c.fuel_density_g_per_l = 836;
  return c;
}

const EngineModel& VectoEngine() {
  static const EngineModel* engine = [] {
    auto e = EngineModel::Load(VectoConfig());
    EXPECT_TRUE(e.ok()) << e.status();
    return new EngineModel(e.ok() ? std::move(e).value() : EngineModel());
  }();
  return *engine;
}

TEST(VectoEngineTest, GenericLongHaulEngineLoadsWithPlausibleNumbers) {
  const EngineModel& e = VectoEngine();
  ASSERT_GT(e.num_speeds(), 0);
  EXPECT_TRUE(e.from_vecto());
  EXPECT_FALSE(e.repair_report().repaired);
  EXPECT_EQ(e.repair_report().dip_cells_changed, 0);
  // The .vfld: 2300 N*m from 1000 to 1400 rpm, drag -160 N*m at 1000 rpm, -320 at 2100.
  EXPECT_DOUBLE_EQ(e.PeakTorqueNm(), 2300);
  EXPECT_NEAR(e.MaxTorqueNm(1200), 2300, 1e-9);
  EXPECT_NEAR(e.MotoringTorqueNm(1000), -160, 1e-9);
  EXPECT_NEAR(e.MotoringTorqueNm(2100), -320, 1e-9);
  // The .vmap: 1256 g/h at idle (560 rpm, 0 N*m), on a grid node.
  EXPECT_NEAR(e.IdleFuelGPerS(), 1256.0 / 3600, 1e-12);
  EXPECT_EQ(e.FuelRateGPerS(1000, -160), 0.0);
  const EngineRepairReport& r = e.repair_report();
  EXPECT_GT(r.min_bsfc_g_per_kwh, 175);
  EXPECT_LT(r.min_bsfc_g_per_kwh, 200);
  EXPECT_GT(r.willans_efficiency_min, 0.3);
  EXPECT_LT(r.willans_efficiency_max, 0.55);
  const VectoMapReport& v = e.vecto_report();
  EXPECT_EQ(v.map_points, 112);
  EXPECT_TRUE(v.covers_convex_hull);
  EXPECT_EQ(v.full_load_points, 10);
  EXPECT_DOUBLE_EQ(v.pt1_min_s, 0.25);
  EXPECT_DOUBLE_EQ(v.pt1_max_s, 0.6);
}

TEST(VectoEngineTest, FuelRisesWithTorqueAboveTheMotoringCurve) {
  const EngineModel& e = VectoEngine();
  for (double rpm = e.idle_rpm(); rpm <= e.governed_rpm(); rpm += 5.0) {
    double prev = 0.0;
    for (double t = e.MotoringTorqueNm(rpm) + 1.0; t <= e.MaxTorqueNm(rpm); t += 1.0) {
      const double f = e.FuelRateGPerS(rpm, t);
      ASSERT_GT(f, prev) << rpm << " rpm, " << t << " N*m";
      prev = f;
    }
  }
}

TEST(VectoEngineTest, ResamplingErrorIsSmall) {
  const VectoMapReport& v = VectoEngine().vecto_report();
  EXPECT_GT(v.error_points, 90);
  EXPECT_GT(v.random_points, 9000);
  // Measured (README): 8.5e-5 g/s at the map's points, 0.0057 g/s at most and 0.00033 g/s rms
  // at random points, against 0.35 g/s at idle and 18.8 g/s at rated power.
  EXPECT_LT(v.max_error_at_map_points_g_per_s, 1e-3);
  EXPECT_LT(v.max_error_random_g_per_s, 0.02);
  EXPECT_LT(v.rms_error_random_g_per_s, 1e-3);
  EXPECT_EQ(v.envelope_nodes_extrapolated, 0);
}

TEST(VectoEngineTest, GridMatchesTheMapFileAtItsPoints) {
  const EngineModel& e = VectoEngine();
  auto map = ReadVectoFuelMap(ResolveDataPath(VectoConfig().fuel_map));
  ASSERT_TRUE(map.ok()) << map.status();
  int compared = 0;
  for (const auto& p : *map) {
    if (p.torque_nm <= e.MotoringTorqueNm(p.rpm) || p.torque_nm > e.MaxTorqueNm(p.rpm)) continue;
    ++compared;
    EXPECT_NEAR(e.FuelRateGPerS(p.rpm, p.torque_nm), p.fuel_g_per_h / 3600, 1e-3)
        << p.rpm << " " << p.torque_nm;
  }
  EXPECT_GT(compared, 90);
}

// A VECTO engine from fuel map `f` (g/h) at n scattered points and the corners of the
// envelope, with a three-point full-load curve over 600-2,200 rpm.
template <typename F>
absl::StatusOr<EngineModel> EngineOnScatteredMap(int n, F f) {
  auto points = RandomPoints(n, 500, 2300, -400, 2500, f);
  for (double rpm : {500.0, 2300.0}) {
    for (double t : {-400.0, 2500.0}) points.push_back({rpm, t, f(rpm, t)});
  }
  auto map = DelaunayMap::Triangulate(points);
  if (!map.ok()) return map.status();
  EngineConfig c = VectoConfig();
  c.idle_rpm = 600;
  c.governed_rpm = 2200;
  return EngineModel::BuildVecto(c, *map, {600, 1200, 2200}, {1200, 2300, 1100},
                                 {-150, -200, -330});
}

TEST(VectoEngineTest, APlaneMapIsReproducedOnTheGrid) {
  // fuel = a + b*rpm + c*T (g/h) on scattered points covering the envelope.
  auto plane = [](double rpm, double t) { return 500.0 + 2.0 * rpm + 18.0 * t; };
  auto e = EngineOnScatteredMap(200, plane);
  ASSERT_TRUE(e.ok()) << e.status();
  for (double rpm = 600; rpm <= 2200; rpm += 13.7) {
    for (double t = e->MotoringTorqueNm(rpm) + 0.5; t <= e->MaxTorqueNm(rpm); t += 17.3) {
      EXPECT_NEAR(e->FuelRateGPerS(rpm, t), plane(rpm, t) / 3600, 1e-9) << rpm << " " << t;
    }
  }
  EXPECT_LT(e->vecto_report().max_error_random_g_per_s, 1e-9);
}

TEST(VectoEngineTest, AMapWhoseFuelDoesNotRiseWithTorqueLoadsWithoutAWillansLine) {
  // The fuzzer's find: a flat map made the Willans-line diagnostic divide by a zero slope.
  auto e = EngineOnScatteredMap(50, [](double, double) { return 900.0; });
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->repair_report().willans_efficiency_min, 0.0);
  EXPECT_EQ(e->repair_report().willans_efficiency_max, 0.0);
  EXPECT_NEAR(e->FuelRateGPerS(1500, 1000), 900.0 / 3600, 1e-9);
}

TEST(VectoEngineTest, ReadsCommentsByteOrderMarkAndCrlf) {
  TempDir dir;
  EngineConfig c = VectoConfig();
  c.idle_rpm = 600;
  c.governed_rpm = 2000;
  c.fuel_map = dir.Write("m.vmap",
                         "\xEF\xBB\xBF# generic map\r\nengine speed [rpm], torque [Nm], fuel "
                         "consumption [g/h]\r\n600,-50,0\r\n# a comment line\r\n600,1500,9000 "
                         "# trailing comment\r\n\r\n2000,-150,0\r\n2000,1500,40000\r\n");
  c.full_load = dir.Write("f.vfld",
                          "engine speed [rpm],full load torque [Nm],motoring torque [Nm]\n"
                          "2000,1400,-150\n600,1400,-50\n");
  auto e = EngineModel::Load(c);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_NEAR(e->FuelRateGPerS(600, 1400), (9000.0 * 1450 / 1550) / 3600, 1e-6);
  EXPECT_EQ(e->vecto_report().pt1_max_s, 0.0);
}

// Load() with a written .vmap (and the shipped .vfld); returns the error message.
std::string VmapError(const TempDir& dir, const std::string& text, std::string* path) {
  EngineConfig c = VectoConfig();
  *path = dir.Write("bad.vmap", text);
  c.fuel_map = *path;
  auto e = EngineModel::Load(c);
  EXPECT_FALSE(e.ok());
  return e.ok() ? "" : std::string(e.status().message());
}

constexpr char kVmapHeader[] = "engine speed [rpm], torque [Nm], fuel consumption [g/h]\n";

TEST(VectoEngineTest, MapErrorsNameTheFileAndTheLine) {
  TempDir dir;
  std::string path;
  EXPECT_THAT(VmapError(dir, "engine speed [rpm], torque [Nm]\n600,0\n", &path),
              HasSubstr(path + ":1: no column 'fuel consumption'"));
  EXPECT_THAT(VmapError(dir, std::string(kVmapHeader) + "600,0,1000\n600,abc,2000\n", &path),
              HasSubstr(path + ":3: column 'torque' value 'abc' is not a number"));
  EXPECT_THAT(VmapError(dir,
                        std::string(kVmapHeader) +
                            "600,0,1000\n600,500,3000\n# comment\n600,0,1100\n2000,0,3000\n",
                        &path),
              HasSubstr(path + ":5: duplicate point (600 rpm, 0 Nm), first on line 2"));
  EXPECT_THAT(VmapError(dir, std::string(kVmapHeader) + "600,0,1000\n2000,0,3000\n", &path),
              HasSubstr(path + ": a fuel map needs at least 3 points"));
  EXPECT_THAT(
      VmapError(dir, std::string(kVmapHeader) + "600,0,1000\n1000,500,2000\n1400,1000,3000\n",
                &path),
      HasSubstr(path + ": all points lie on one line"));
  EXPECT_THAT(VmapError(dir, std::string(kVmapHeader) + "600,0,1000\n600,500,-3\n", &path),
              HasSubstr(path + ":3: fuel consumption must be >= 0 g/h"));
  EXPECT_THAT(VmapError(dir, std::string(kVmapHeader) + "600,0\n", &path),
              HasSubstr(path + ":2: expected 3 cells as in the header, got 2"));
  EXPECT_THAT(VmapError(dir, "600,0,1000\n600,500,2000\n", &path),
              HasSubstr(path + ":1: the first line is data"));
  EXPECT_THAT(VmapError(dir, "# only a comment\n", &path), HasSubstr(path + ": no header line"));
}

TEST(VectoEngineTest, FullLoadErrorsNameTheFileAndTheLine) {
  TempDir dir;
  EngineConfig c = VectoConfig();
  c.full_load = dir.path() + "/bad.vfld";
  auto error = [&](const std::string& text) {
    dir.Write("bad.vfld", text);
    auto e = EngineModel::Load(c);
    EXPECT_FALSE(e.ok());
    return e.ok() ? std::string() : std::string(e.status().message());
  };
  EXPECT_THAT(error("engine speed [rpm], full load torque [Nm]\n600,1000\n2000,1000\n"),
              HasSubstr(c.full_load + ":1: no column 'motoring torque'"));
  EXPECT_THAT(error("n [U/min],Mfull [Nm],Mdrag [Nm],<PT1> [s]\n600,1000,-100,0.6\n"
                    "2100,1000,-300,-1\n"),
              HasSubstr(c.full_load + ":3: PT1 must be >= 0 s"));
  EXPECT_THAT(
      error("n,Mfull,Mdrag\n600,1000,-100\n2100,1000,-300\n600,900,-90\n"),
      HasSubstr(c.full_load + ":4: a second row for engine speed 600 rpm (the other on line 2)"));
  EXPECT_THAT(error("n,Mfull,Mdrag\n600,1000,50\n2100,1000,-300\n"),
              HasSubstr(c.full_load + ":2: motoring torque must be <= 0 Nm"));
  EXPECT_THAT(error("n,Mfull,Mdrag\n600,1000,-100\n"),
              HasSubstr(c.full_load + ": a full-load curve needs at least 2 rows"));
  // A curve ending below the configured governed speed.
  EXPECT_THAT(error("n,Mfull,Mdrag\n560,1000,-100\n1800,1000,-300\n"),
              HasSubstr("engine.governed_rpm (2100)"));
}

TEST(VectoEngineTest, ShippedConfigDrivesTheCycles) {
  auto c = LoadSimConfig(std::string(RPL_SOURCE_DIR) + "/deploy/config/sim_vecto_engine.yaml");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->engine.format, "vecto");
  EXPECT_EQ(c->engine.idle_rpm, 560);
  EXPECT_EQ(c->engine.governed_rpm, 2100);
  EXPECT_EQ(c->engine.fuel_density_g_per_l, 836);
  // Only the engine differs from the defaults.
  EXPECT_EQ(c->vehicle.mass_kg, SimConfig().vehicle.mass_kg);
  EXPECT_EQ(c->transmission.gearbox, "eaton_fuller_rtlo12610b");
  auto world = MakeWorld("ftp75+hudds", *c);
  ASSERT_NE(world, nullptr);
  EXPECT_TRUE(world->engine().from_vecto());
  EXPECT_DOUBLE_EQ(world->engine().PeakTorqueNm(), 2300);
}

TEST(VectoEngineTest, DamagedMapsGiveErrorsOrFiniteModels) {
  std::ifstream in(ResolveDataPath(VectoConfig().fuel_map), std::ios::binary);
  const std::string original((std::istreambuf_iterator<char>(in)), {});
  ASSERT_GT(original.size(), 1000u);
  TempDir dir;
  EngineConfig c = VectoConfig();
  std::mt19937_64 rng(5);
  const std::string alphabet = "0123456789.,-+#e\n x";
  for (int k = 0; k < 60; ++k) {
    std::string text = original;
    for (int edits = 1 + k % 4; edits > 0; --edits) {
      const size_t at = rng() % text.size();
      switch (rng() % 3) {
        case 0:
          text[at] = alphabet[rng() % alphabet.size()];
          break;
        case 1:
          text.erase(at, 1 + rng() % 40);
          break;
        default:
          text.insert(at, text.substr(rng() % text.size(), 1 + rng() % 40));
          break;
      }
    }
    c.fuel_map = dir.Write("damaged.vmap", text);
    auto e = EngineModel::Load(c);
    if (!e.ok()) {
      EXPECT_THAT(std::string(e.status().message()), HasSubstr(c.fuel_map)) << k;
      continue;
    }
    for (double rpm = 500; rpm <= 2200; rpm += 100) {
      for (double t = -400; t <= 2400; t += 200) {
        ASSERT_TRUE(std::isfinite(e->FuelRateGPerS(rpm, t))) << k << " " << rpm << " " << t;
      }
    }
  }
}

TEST(VectoEngineTest, UnknownFormatIsRejectedByTheConfig) {
  SimConfig c;
  c.engine.format = "vmap";
  EXPECT_THAT(std::string(c.Validate().message()),
              HasSubstr("engine.format 'vmap' must be one of grid, vecto"));
}

}  // namespace
}  // namespace rpl::fleet_sim
