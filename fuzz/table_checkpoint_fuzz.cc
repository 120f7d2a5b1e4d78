// A replay table checkpoint (replay/table.h Table::Load; format in replay/README.md), as
// rpl-replay reads it at start-up, for a table of spec {4, 11} holding at most 64 sequences.
// The input is decoded as it is and with its checksum made right. A loaded table samples,
// and saves a checkpoint that loads again with the same size and counters.
#include <cstddef>
#include <cstdint>

#include "fuzz/fuzz_util.h"
#include "replay/table.h"

namespace {

void Decode(std::string_view bytes) {
  const std::string path = rpl::fuzz::WriteScratch("table.ckpt", bytes);
  rpl::replay::TableOptions options;
  options.max_size = 64;
  options.spec = {4, 11};
  auto table = rpl::replay::Table::Load(path, options);
  if (!table.ok()) {
    rpl::fuzz::Explain(table.status().ToString());
    rpl::fuzz::Check(!table.status().message().empty(), "an error without a message");
    return;
  }
  const rpl::replay::TableInfo info = (*table)->Info();
  rpl::fuzz::Check(info.size >= 0 && info.size <= 64, "size out of range");
  if (info.size > 0) rpl::fuzz::Check((*table)->TrySample(2).ok(), "a loaded table cannot sample");
  const std::string again = rpl::fuzz::ScratchDir() + "/table_again.ckpt";
  rpl::fuzz::Check((*table)->Save(again).ok(), "a loaded table cannot save");
  auto back = rpl::replay::Table::Load(again, options);
  rpl::fuzz::Check(back.ok(), "a saved checkpoint does not load");
  rpl::fuzz::Check((*back)->size() == (*table)->size() &&
                       (*back)->inserts() == (*table)->inserts(),
                   "a saved checkpoint loads differently");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  Decode(bytes);
  if (size >= 8) Decode(rpl::fuzz::WithFixedChecksum(bytes));
  return 0;
}
