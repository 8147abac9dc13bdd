// Builds without the AVX-512 kernels (not GCC on x86-64, trainer/CMakeLists.txt): the DP uses
// the portable kernels only, as on a CPU without AVX-512.
#include "cpd_kernels.hpp"

namespace gap::trainer::cpd_detail {

const Avx512Kernels* avx512_kernels() { return nullptr; }

}  // namespace gap::trainer::cpd_detail
