// Device and pinned host buffers that only grow: steady-state calls reuse them and allocate
// nothing (allocation_count() lets tests check that).
#pragma once

#include <cuda_runtime.h>

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <utility>

#include "scatterconv/cuda/error.cuh"

namespace scatterconv::cuda {

// Number of cudaMalloc / cudaMallocHost calls made by the backend's buffers so far.
inline std::atomic<int64_t>& allocation_counter() {
  static std::atomic<int64_t> count{0};
  return count;
}
inline int64_t allocation_count() { return allocation_counter().load(); }

template <class T>
class DeviceBuffer {
 public:
  DeviceBuffer() = default;
  explicit DeviceBuffer(size_t n) { reserve(n); }
  DeviceBuffer(const DeviceBuffer&) = delete;
  DeviceBuffer& operator=(const DeviceBuffer&) = delete;
  DeviceBuffer(DeviceBuffer&& o) noexcept
      : ptr_(std::exchange(o.ptr_, nullptr)), capacity_(std::exchange(o.capacity_, 0)) {}
  DeviceBuffer& operator=(DeviceBuffer&& o) noexcept {
    if (this != &o) {
      release();
      ptr_ = std::exchange(o.ptr_, nullptr);
      capacity_ = std::exchange(o.capacity_, 0);
    }
    return *this;
  }
  ~DeviceBuffer() { release(); }

  // Makes room for n elements; contents are not kept when it grows. Never shrinks.
  void reserve(size_t n) {
    if (n <= capacity_) return;
    release();
    void* p = nullptr;
    SCATTERCONV_CUDA_CHECK(cudaMalloc(&p, n * sizeof(T)));
    ++allocation_counter();
    ptr_ = static_cast<T*>(p);
    capacity_ = n;
  }
  void release() noexcept {
    if (ptr_) cudaFree(ptr_);  // no throw from a destructor; a failed free leaks at worst
    ptr_ = nullptr;
    capacity_ = 0;
  }

  T* data() { return ptr_; }
  const T* data() const { return ptr_; }
  size_t capacity() const { return capacity_; }

 private:
  T* ptr_ = nullptr;
  size_t capacity_ = 0;
};

template <class T>
class PinnedBuffer {
 public:
  PinnedBuffer() = default;
  PinnedBuffer(const PinnedBuffer&) = delete;
  PinnedBuffer& operator=(const PinnedBuffer&) = delete;
  ~PinnedBuffer() {
    if (ptr_) cudaFreeHost(ptr_);
  }
  void reserve(size_t n) {
    if (n <= capacity_) return;
    if (ptr_) cudaFreeHost(ptr_);
    ptr_ = nullptr;
    capacity_ = 0;
    void* p = nullptr;
    SCATTERCONV_CUDA_CHECK(cudaMallocHost(&p, n * sizeof(T)));
    ++allocation_counter();
    ptr_ = static_cast<T*>(p);
    capacity_ = n;
  }
  T* data() { return ptr_; }

 private:
  T* ptr_ = nullptr;
  size_t capacity_ = 0;
};

}  // namespace scatterconv::cuda
