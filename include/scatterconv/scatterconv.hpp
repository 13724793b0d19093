// scatterconv: sparse, submanifold and transposed convolution by scattering, on the CPU.
// The whole CPU library; the CUDA backend is <scatterconv/cuda/scatterconv_cuda.cuh>.
#pragma once

#include "scatterconv/concat.hpp"
#include "scatterconv/config.hpp"
#include "scatterconv/conv_params.hpp"
#include "scatterconv/convert.hpp"
#include "scatterconv/cpu/sparse_conv2d.hpp"
#include "scatterconv/cpu/sparse_conv_transpose2d.hpp"
#include "scatterconv/cpu/submanifold_conv2d.hpp"
#include "scatterconv/dense/im2col.hpp"
#include "scatterconv/dense_tensor.hpp"
#include "scatterconv/site_index.hpp"
#include "scatterconv/sparse_tensor.hpp"
#include "scatterconv/tap_geometry.hpp"
#include "scatterconv/weights.hpp"
