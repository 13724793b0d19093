// Transposed (scatter) convolution: each input site scatters to the output positions
// o = i s - p + m d it feeds; the output sites are the union of those reached. With
// kernel == stride (PointPillars' upsampling) no two inputs meet.
#pragma once

#include "scatterconv/cpu/reaching_conv.hpp"

namespace scatterconv::cpu {

// weight: kernel_h x kernel_w x in_channels x out_channels (PyTorch's IOHW ConvTranspose2d weight
// converts with weights_from_torch_conv_transpose2d); bias: out_channels values or nullptr.
template <class T>
void sparse_conv_transpose2d_into(const SparseTensor<T>& input,
                                  const scatterconv::detail::identity_t<T>* weight,
                                  const scatterconv::detail::identity_t<T>* bias, int out_channels,
                                  const Conv2dParams& params, bool relu, SparseTensor<T>& output,
                                  SiteIndex* output_index = nullptr,
                                  Workspace<T>* workspace = nullptr) {
  detail::reaching_conv_into("cpu::sparse_conv_transpose2d", ConvDirection::transposed, input,
                             weight, bias, out_channels, params, relu, output, output_index,
                             workspace);
}

template <class T>
SparseTensor<T> sparse_conv_transpose2d(const SparseTensor<T>& input,
                                        const scatterconv::detail::identity_t<T>* weight,
                                        const scatterconv::detail::identity_t<T>* bias, int out_channels,
                                        const Conv2dParams& params, bool relu = false) {
  SparseTensor<T> output;
  sparse_conv_transpose2d_into(input, weight, bias, out_channels, params, relu, output);
  return output;
}

}  // namespace scatterconv::cpu
