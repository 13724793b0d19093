// Transposed (scatter) convolution: each input site scatters to the output positions
// o = i s - p + m d it feeds; the output sites are the union of those reached. With
// kernel == stride (PointPillars' upsampling) no two inputs meet.
#pragma once

#include "scatterconv/cpu/operator_checks.hpp"
#include "scatterconv/cpu/scatter_engine.hpp"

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
  constexpr const char* op = "cpu::sparse_conv_transpose2d";
  detail::check_operator_args(op, input, weight, out_channels, params, &output);
  const auto grid = conv_transpose_output_grid(input.height, input.width, params, op);
  const auto geometry = TapGeometry::make(params, grid[0], grid[1], ConvDirection::transposed);
  SiteIndex local_index;
  SiteIndex& index = output_index ? *output_index : local_index;
  detail::reached_sites(input, geometry, index, output.coords);
  detail::shape_output(output, input.batch, grid[0], grid[1], out_channels);
  output.features.resize(size_t(index.num_sites()) * out_channels);
  Workspace<T> local_ws;
  detail::scatter_conv(input, weight, bias, out_channels, geometry, index,
                       output.coords.data(), relu, output.features.data(), workspace ? *workspace : local_ws);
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
