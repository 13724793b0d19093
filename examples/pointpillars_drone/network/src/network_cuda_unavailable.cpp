// pointpillars::network_cuda in a build without a CUDA compiler: the same interface
// (network_cuda.hpp), whose CudaNetwork cannot be constructed. `drone-detect --device cuda`
// then fails with this message instead of not linking.
#include "pointpillars_drone/network/network_cuda.hpp"

namespace scatterconv::drone {

struct CudaNetwork::Impl {
  CudaNetworkOptions options;
};

int cuda_device_count(std::string* why) {
  if (why) *why = "this build has no CUDA backend (configured without a CUDA compiler, or SCATTERCONV_ENABLE_CUDA=OFF)";
  return 0;
}
bool cuda_backend_built() { return false; }
int64_t cuda_allocation_count() { return 0; }

CudaNetwork::CudaNetwork(const NetworkLayers&, const PillarConfig&, CudaNetworkOptions) {
  std::string why;
  cuda_device_count(&why);
  throw CudaUnavailable("CUDA network: " + why);
}
CudaNetwork::~CudaNetwork() = default;
CudaNetwork::CudaNetwork(CudaNetwork&&) noexcept = default;
CudaNetwork& CudaNetwork::operator=(CudaNetwork&&) noexcept = default;

// Unreachable: no CudaNetwork can exist in this build.
void CudaNetwork::run(const Pillars&, HeadOutput&, CudaFrameTimes*) {}
void CudaNetwork::run_candidates(const Pillars&, double, HeadOutput&, CudaFrameTimes*) {}
void CudaNetwork::detect(const DetectorPoint*, int64_t, double, HeadOutput&, PillarStats&, CudaFrameTimes*) {}
void CudaNetwork::download_pillars(Pillars&) {}
const CudaNetworkOptions& CudaNetwork::options() const { return impl_->options; }
std::string CudaNetwork::device_name() const { return {}; }
int64_t CudaNetwork::graph_captures() const { return 0; }
int64_t CudaNetwork::graph_nodes() const { return 0; }
int64_t CudaNetwork::capacity_regrows() const { return 0; }
std::vector<int64_t> CudaNetwork::site_capacities() const { return {}; }
int64_t CudaNetwork::last_head_sites() const { return 0; }
int64_t CudaNetwork::last_candidates() const { return 0; }

}  // namespace scatterconv::drone
