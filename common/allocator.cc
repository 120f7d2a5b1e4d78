#include "common/allocator.h"

#include <malloc.h>

namespace rpl {

void TuneAllocatorForLargeBatches() {
#ifdef M_MMAP_THRESHOLD
  mallopt(M_MMAP_THRESHOLD, 256 << 20);  // blocks up to 256 MB come from the heap
  mallopt(M_TRIM_THRESHOLD, 512 << 20);  // and freed memory stays for the next update
#endif
}

}  // namespace rpl
