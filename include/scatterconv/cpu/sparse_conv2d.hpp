// Sparse (regular) convolution: the output sites are every output position that at least one
// active input reaches, so the active set dilates. Any kernel, stride, padding and dilation.
#pragma once

#include "scatterconv/cpu/reaching_conv.hpp"

namespace scatterconv::cpu {

// weight: kernel_h x kernel_w x in_channels x out_channels, row-major; bias: out_channels values
// or nullptr. output is overwritten (its buffers are reused); output_index, when given, receives
// the output's SiteIndex for the submanifold layers that follow.
template <class T>
void sparse_conv2d_into(const SparseTensor<T>& input, const scatterconv::detail::identity_t<T>* weight,
                        const scatterconv::detail::identity_t<T>* bias, int out_channels,
                        const Conv2dParams& params, bool relu, SparseTensor<T>& output,
                        SiteIndex* output_index = nullptr, Workspace<T>* workspace = nullptr) {
  detail::reaching_conv_into("cpu::sparse_conv2d", ConvDirection::forward, input, weight, bias,
                             out_channels, params, relu, output, output_index, workspace);
}

template <class T>
SparseTensor<T> sparse_conv2d(const SparseTensor<T>& input, const scatterconv::detail::identity_t<T>* weight,
                              const scatterconv::detail::identity_t<T>* bias, int out_channels,
                              const Conv2dParams& params, bool relu = false) {
  SparseTensor<T> output;
  sparse_conv2d_into(input, weight, bias, out_channels, params, relu, output);
  return output;
}

}  // namespace scatterconv::cpu
