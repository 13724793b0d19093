// Device-side tensors mirroring SparseTensor and DenseTensor, and the copies to and from the
// host types.
#pragma once

#include <cuda_fp16.h>
#include <cuda_runtime.h>

#include <cstdint>
#include <vector>

#include "scatterconv/cuda/buffer.cuh"
#include "scatterconv/cuda/context.cuh"
#include "scatterconv/detail/check.hpp"
#include "scatterconv/convert.hpp"
#include "scatterconv/dense_tensor.hpp"
#include "scatterconv/sparse_tensor.hpp"

namespace scatterconv::cuda {

// Sites in raster order (batch, y, x), features num_sites x channels row-major, all in device
// memory. The site count is always in device memory (count); num_sites holds it on the host
// too, or -1 when an operator ran with SiteCount::device. capacity bounds the count: kernels
// are launched over rows() = num_sites when known, else capacity.
template <class T>
struct DeviceSparseTensor {
  int batch = 1, height = 0, width = 0, channels = 0;
  int64_t num_sites = 0;
  int64_t capacity = 0;
  DeviceBuffer<int32_t> coords;  // capacity x 3
  DeviceBuffer<T> features;      // capacity x channels
  DeviceBuffer<int32_t> count;   // 1 value

  int64_t rows() const { return num_sites >= 0 ? num_sites : capacity; }
  bool count_on_host() const { return num_sites >= 0; }

  // Shape and room for `cap` sites; keeps the buffers when they are large enough.
  void shape(int b, int h, int w, int c, int64_t cap) {
    batch = b;
    height = h;
    width = w;
    channels = c;
    capacity = cap;
    coords.reserve(size_t(cap) * 3);
    features.reserve(size_t(cap) * size_t(c));
    count.reserve(1);
  }
};

// Channels-last B x H x W x C in device memory.
template <class T>
struct DeviceDenseTensor {
  int batch = 1, height = 0, width = 0, channels = 0;
  DeviceBuffer<T> data;
  int64_t pixels() const { return int64_t(batch) * height * width; }
  int64_t size() const { return pixels() * channels; }
  void shape(int b, int h, int w, int c) {
    batch = b;
    height = h;
    width = w;
    channels = c;
    data.reserve(size_t(size()));
  }
};

namespace detail {

template <int = 0>
__global__ void set_count_kernel(int32_t* count, int32_t value) {
  enter_dependent_grid();
  *count = value;
}

inline void set_device_count(Context& ctx, int32_t* count, int64_t value) {
  launch_kernel(ctx.programmatic(), set_count_kernel<0>, 1, 1, 0, ctx.stream(), "set_count_kernel",
                count, int32_t(value));
}

// The device count of a tensor, read back (synchronises the stream).
inline int64_t read_count(Context& ctx, const int32_t* count) {
  int32_t* h = ctx.ws.host_count.data();
  SCATTERCONV_CUDA_CHECK(
      cudaMemcpyAsync(h, count, sizeof(int32_t), cudaMemcpyDeviceToHost, ctx.stream()));
  ctx.synchronize();
  return *h;
}

}  // namespace detail

// Host -> device. The host tensor is validated first (check_sparse_tensor: shape, sizes, coords
// inside the grid, raster order, no duplicates) unless validate is false. capacity, when larger
// than the site count, reserves room for later frames (graph replays with more sites).
template <class T>
void to_device(Context& ctx, const SparseTensor<T>& host, DeviceSparseTensor<T>& dev,
               bool validate = true, int64_t capacity = 0) {
  if (validate) scatterconv::detail::check_sparse_tensor("cuda::to_device", "host", host);
  const int64_t n = host.num_sites();
  dev.shape(host.batch, host.height, host.width, host.channels, capacity > n ? capacity : n);
  dev.num_sites = n;
  if (n > 0) {
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(dev.coords.data(), host.coords.data(),
                                           sizeof(int32_t) * size_t(n) * 3,
                                           cudaMemcpyHostToDevice, ctx.stream()));
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(dev.features.data(), host.features.data(),
                                           sizeof(T) * size_t(n) * size_t(host.channels),
                                           cudaMemcpyHostToDevice, ctx.stream()));
  }
  detail::set_device_count(ctx, dev.count.data(), n);
  // Pageable sources: make sure the host vectors may change once we return.
  ctx.synchronize();
}

template <class T>
DeviceSparseTensor<T> to_device(Context& ctx, const SparseTensor<T>& host, bool validate = true) {
  DeviceSparseTensor<T> dev;
  to_device(ctx, host, dev, validate);
  return dev;
}

// Device -> host (synchronises; reads the device count when the host does not know it).
template <class T>
SparseTensor<T> to_host(Context& ctx, const DeviceSparseTensor<T>& dev) {
  SparseTensor<T> host;
  host.batch = dev.batch;
  host.height = dev.height;
  host.width = dev.width;
  host.channels = dev.channels;
  const int64_t n = dev.count_on_host() ? dev.num_sites : detail::read_count(ctx, dev.count.data());
  // A count the buffers cannot hold is a broken tensor: say so instead of copying past them.
  if (n < 0 || n > dev.capacity || size_t(n) * 3 > dev.coords.capacity() ||
      size_t(n) * size_t(dev.channels) > dev.features.capacity())
    scatterconv::detail::fail("cuda::to_host", "the tensor's ", dev.count_on_host() ? "host" : "device",
                              " count ", n, " does not fit its capacity ", dev.capacity, " (buffers of ",
                              dev.coords.capacity() / 3, " sites)");
  host.coords.resize(size_t(n) * 3);
  host.features.resize(size_t(n) * size_t(dev.channels));
  if (n > 0) {
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(host.coords.data(), dev.coords.data(),
                                           sizeof(int32_t) * size_t(n) * 3,
                                           cudaMemcpyDeviceToHost, ctx.stream()));
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(host.features.data(), dev.features.data(),
                                           sizeof(T) * host.features.size(),
                                           cudaMemcpyDeviceToHost, ctx.stream()));
  }
  ctx.synchronize();
  return host;
}

template <class T>
void to_device(Context& ctx, const DenseTensor<T>& host, DeviceDenseTensor<T>& dev) {
  scatterconv::detail::check_dense("cuda::to_device", host);
  dev.shape(host.batch, host.height, host.width, host.channels);
  SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(dev.data.data(), host.data.data(),
                                         sizeof(T) * host.data.size(), cudaMemcpyHostToDevice,
                                         ctx.stream()));
  ctx.synchronize();
}

template <class T>
DenseTensor<T> to_host(Context& ctx, const DeviceDenseTensor<T>& dev) {
  DenseTensor<T> host(dev.batch, dev.height, dev.width, dev.channels);
  SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(host.data.data(), dev.data.data(),
                                         sizeof(T) * host.data.size(), cudaMemcpyDeviceToHost,
                                         ctx.stream()));
  ctx.synchronize();
  return host;
}

// Copies a device tensor's coords to the host and runs the CPU checks on them (grid, raster
// order, duplicates). O(N) plus one synchronisation; the operators call it on their inputs when
// ctx.validate_inputs is set.
template <class T>
void validate_on_host(Context& ctx, const DeviceSparseTensor<T>& dev, const char* op,
                      const char* name = "input") {
  scatterconv::detail::check_grid(op, name, dev.batch, dev.height, dev.width);
  if (dev.channels < 1) scatterconv::detail::fail(op, name, ".channels = ", dev.channels, " must be >= 1");
  const int64_t n = detail::read_count(ctx, dev.count.data());
  if (n < 0 || n > dev.capacity)
    scatterconv::detail::fail(op, name, " has ", n, " sites on the device but capacity ",
                              dev.capacity);
  if (dev.num_sites >= 0 && dev.num_sites != n)
    scatterconv::detail::fail(op, name, ".num_sites = ", dev.num_sites,
                              " but the device count is ", n);
  SparseTensor<unsigned char> probe;  // coords only; features sized to pass the size check
  probe.batch = dev.batch;
  probe.height = dev.height;
  probe.width = dev.width;
  probe.channels = dev.channels;
  probe.coords.resize(size_t(n) * 3);
  probe.features.resize(size_t(n) * size_t(dev.channels));
  if (n > 0)
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(probe.coords.data(), dev.coords.data(),
                                           sizeof(int32_t) * size_t(n) * 3,
                                           cudaMemcpyDeviceToHost, ctx.stream()));
  ctx.synchronize();
  scatterconv::detail::check_sparse_tensor(op, name, probe);
}

}  // namespace scatterconv::cuda
