// Submanifold convolution: the output sites are exactly the input sites; products that land on
// an inactive position are dropped. Stride 1, odd kernel, padding dilation * (kernel - 1) / 2.
#pragma once

#include "scatterconv/cpu/operator_checks.hpp"
#include "scatterconv/cpu/scatter_engine.hpp"

namespace scatterconv::cpu {

// index must describe input's sites (SiteIndex(input), or the output_index of the sparse conv
// that made input): consecutive submanifold layers share it instead of rebuilding it.
template <class T>
void submanifold_conv2d_into(const SparseTensor<T>& input, const SiteIndex& index,
                             const scatterconv::detail::identity_t<T>* weight,
                             const scatterconv::detail::identity_t<T>* bias, int out_channels,
                             const Conv2dParams& params, bool relu, SparseTensor<T>& output,
                             Workspace<T>* workspace = nullptr) {
  constexpr const char* op = "cpu::submanifold_conv2d";
  detail::check_operator_args(op, input, weight, out_channels, params, &output);
  scatterconv::detail::check_submanifold_params(op, params);
  if (!index.matches(input))
    scatterconv::detail::fail(op, "index (", index.batch(), " x ", index.height(), " x ",
                              index.width(), ", ", index.num_sites(),
                              " sites) does not describe the sites of input (", input.batch,
                              " x ", input.height, " x ", input.width, ", ", input.num_sites(),
                              " sites)");
  const auto geometry =
      TapGeometry::make(params, input.height, input.width, ConvDirection::forward);
  output.coords = input.coords;
  detail::shape_output(output, input.batch, input.height, input.width, out_channels);
  output.features.resize(size_t(input.num_sites()) * out_channels);
  Workspace<T> local_ws;
  detail::scatter_conv(input, weight, bias, out_channels, geometry, index,
                       output.coords.data(), relu, output.features.data(), workspace ? *workspace : local_ws);
}

template <class T>
SparseTensor<T> submanifold_conv2d(const SparseTensor<T>& input, const SiteIndex& index,
                                   const scatterconv::detail::identity_t<T>* weight,
                                   const scatterconv::detail::identity_t<T>* bias, int out_channels,
                                   const Conv2dParams& params, bool relu = false) {
  SparseTensor<T> output;
  submanifold_conv2d_into(input, index, weight, bias, out_channels, params, relu, output);
  return output;
}

template <class T>
SparseTensor<T> submanifold_conv2d(const SparseTensor<T>& input,
                                   const scatterconv::detail::identity_t<T>* weight,
                                   const scatterconv::detail::identity_t<T>* bias, int out_channels,
                                   const Conv2dParams& params, bool relu = false) {
  scatterconv::detail::check_sparse_tensor("cpu::submanifold_conv2d", "input", input);
  SiteIndex index;
  index.assign(input.batch, input.height, input.width, input.coords);
  return submanifold_conv2d(input, index, weight, bias, out_channels, params, relu);
}

}  // namespace scatterconv::cpu
