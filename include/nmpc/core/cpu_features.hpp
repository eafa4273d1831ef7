// What the CPU this process runs on offers beyond the baseline x86-64 instruction set (SSE2) the
// library is built for. The AVX2 kernels (src/qp/detail/avx2_kernels.hpp) and the text models'
// compile flags (model_jit.hpp) read it.
#pragma once

namespace nmpc {

/// True on x86-64 (GCC or Clang builds) when the CPU has AVX2 and FMA and the environment does not
/// set NMPC_DISABLE_AVX2 (to a value other than 0). Read once, at the first call.
bool cpu_has_avx2_fma();

}  // namespace nmpc
