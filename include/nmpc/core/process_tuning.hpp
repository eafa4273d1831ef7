// Process-wide tuning for a control process that runs IPOPT-based controllers.
//
// IPOPT and MUMPS allocate and free megabytes at every solve. By default glibc returns that memory
// to the system at each free and the next solve faults it back in: on this project's machines that
// was 40% of an IPOPT MPC step. keep_heap_mapped() tells glibc to keep freed memory mapped (trim
// threshold 256 MiB, mmap threshold 32 MiB, glibc's largest), which is what a long-running control
// loop wants anyway. Call it
// once, at the start of main(); it changes nothing else. Our own solvers do not need it: their
// steps allocate nothing.
#pragma once

namespace nmpc {

/// Keeps freed heap memory mapped (glibc mallopt). True when glibc took every setting; false on
/// other C libraries, where it does nothing.
bool keep_heap_mapped();

}  // namespace nmpc
