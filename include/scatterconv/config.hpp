// scatterconv: configuration shared by every header.
#pragma once

// Geometry helpers are used from host code and from CUDA kernels alike, so the CUDA backend
// computes exactly the same output positions as the CPU one.
#if defined(__CUDACC__)
#define SCATTERCONV_HD __host__ __device__
#else
#define SCATTERCONV_HD
#endif

#define SCATTERCONV_VERSION_MAJOR 0
#define SCATTERCONV_VERSION_MINOR 1
#define SCATTERCONV_VERSION_PATCH 0
