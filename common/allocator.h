// Process-wide allocator settings for the learner's batch workloads.
//
// An MPO update allocates and frees matrices of several MB (e.g. 3,072 states x 40 samples).
// glibc serves blocks above its mmap threshold with mmap/munmap, so every update page-faults
// and zeroes its buffers afresh; measured on a 5-cycle `rpl train` run: 8.0 s of 11.0 s CPU was
// kernel time. Raising the thresholds keeps the blocks in the heap (4x faster end to end).
#ifndef RPL_COMMON_ALLOCATOR_H_
#define RPL_COMMON_ALLOCATOR_H_

namespace rpl {

// Call once at the start of main(), before threads start. Harmless to call again.
void TuneAllocatorForLargeBatches();

}  // namespace rpl

#endif  // RPL_COMMON_ALLOCATOR_H_
