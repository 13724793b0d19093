// scatterconv's CUDA backend: sparse, submanifold and transposed convolution by scattering on
// device tensors, the dense im2col + cuBLAS baseline, and sparse concat. See docs/cuda.md.
#pragma once

#include "scatterconv/cuda/buffer.cuh"
#include "scatterconv/cuda/concat.cuh"
#include "scatterconv/cuda/context.cuh"
#include "scatterconv/cuda/dense.cuh"
#include "scatterconv/cuda/error.cuh"
#include "scatterconv/cuda/ops.cuh"
#include "scatterconv/cuda/scan.cuh"
#include "scatterconv/cuda/sites.cuh"
#include "scatterconv/cuda/tensor.cuh"
