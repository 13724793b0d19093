// Argument checks common to the CPU operators.
#pragma once

#include "scatterconv/conv_params.hpp"
#include "scatterconv/sparse_tensor.hpp"

namespace scatterconv::cpu::detail {

template <class T>
void check_operator_args(const char* op, const SparseTensor<T>& input, const T* weight,
                         int out_channels, const Conv2dParams& params,
                         const SparseTensor<T>* output) {
  scatterconv::detail::check_sparse_tensor(op, "input", input);
  scatterconv::detail::check_params(op, params);
  if (weight == nullptr) scatterconv::detail::fail(op, "weight is null");
  if (out_channels < 1)
    scatterconv::detail::fail(op, "out_channels = ", out_channels, " must be >= 1");
  if (output == &input) scatterconv::detail::fail(op, "output must not be the input tensor");
}

template <class T>
void shape_output(SparseTensor<T>& output, int batch, int height, int width, int channels) {
  output.batch = batch;
  output.height = height;
  output.width = width;
  output.channels = channels;
}

}  // namespace scatterconv::cpu::detail
