// The body shared by sparse_conv2d and sparse_conv_transpose2d: operators whose output sites
// are the positions their inputs reach, differing only in the direction of the tap map.
#pragma once

#include "scatterconv/cpu/operator_checks.hpp"
#include "scatterconv/cpu/scatter_engine.hpp"

namespace scatterconv::cpu::detail {

template <class T>
void reaching_conv_into(const char* op, ConvDirection direction, const SparseTensor<T>& input,
                        const T* weight, const T* bias, int out_channels,
                        const Conv2dParams& params, bool relu, SparseTensor<T>& output,
                        SiteIndex* output_index, Workspace<T>* workspace) {
  check_operator_args(op, input, weight, out_channels, params, &output);
  const auto grid = direction == ConvDirection::forward
                        ? conv_output_grid(input.height, input.width, params, op)
                        : conv_transpose_output_grid(input.height, input.width, params, op);
  const auto geometry = TapGeometry::make(params, grid[0], grid[1], direction);
  SiteIndex local_index;
  SiteIndex& index = output_index ? *output_index : local_index;
  reached_sites(input, geometry, index, output.coords);
  shape_output(output, input.batch, grid[0], grid[1], out_channels);
  output.features.resize(size_t(index.num_sites()) * out_channels);
  Workspace<T> local_ws;
  scatter_conv(input, weight, bias, out_channels, geometry, index, output.coords.data(), relu,
               output.features.data(), workspace ? *workspace : local_ws);
}

}  // namespace scatterconv::cpu::detail
