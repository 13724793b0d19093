// Sparse (regular) convolution: the output sites are every output position that at least one
// active input reaches, so the active set dilates. Any kernel, stride, padding and dilation.
#pragma once

#include "scatterconv/cpu/operator_checks.hpp"
#include "scatterconv/cpu/scatter_engine.hpp"

namespace scatterconv::cpu {

// weight: kernel_h x kernel_w x in_channels x out_channels, row-major; bias: out_channels values
// or nullptr. output is overwritten (its buffers are reused); output_index, when given, receives
// the output's SiteIndex for the submanifold layers that follow.
template <class T>
void sparse_conv2d_into(const SparseTensor<T>& input, const scatterconv::detail::identity_t<T>* weight,
                        const scatterconv::detail::identity_t<T>* bias, int out_channels,
                        const Conv2dParams& params, bool relu, SparseTensor<T>& output,
                        SiteIndex* output_index = nullptr, Workspace<T>* workspace = nullptr) {
  constexpr const char* op = "cpu::sparse_conv2d";
  detail::check_operator_args(op, input, weight, out_channels, params, &output);
  const auto grid = conv_output_grid(input.height, input.width, params, op);
  const auto geometry = TapGeometry::make(params, grid[0], grid[1], ConvDirection::forward);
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
SparseTensor<T> sparse_conv2d(const SparseTensor<T>& input, const scatterconv::detail::identity_t<T>* weight,
                              const scatterconv::detail::identity_t<T>* bias, int out_channels,
                              const Conv2dParams& params, bool relu = false) {
  SparseTensor<T> output;
  sparse_conv2d_into(input, weight, bias, out_channels, params, relu, output);
  return output;
}

}  // namespace scatterconv::cpu
