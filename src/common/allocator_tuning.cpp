#include "cuffwatch/common/allocator_tuning.hpp"

#include <cstdlib>   // first: it defines __GLIBC__ on glibc

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace cuffwatch::common {

void tune_allocator() {
#if defined(__GLIBC__)
  // Fixed values also turn off glibc's sliding threshold, which rises only after a large block was freed once.
  mallopt(M_MMAP_THRESHOLD, mmap_threshold_bytes);
  mallopt(M_TRIM_THRESHOLD, trim_threshold_bytes);
#endif
}

}  // namespace cuffwatch::common
