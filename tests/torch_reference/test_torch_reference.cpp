// The scatter operators against PyTorch's dense layers (cases written by make_cases.py): values
// at the output sites, the bias alone everywhere else, PyTorch's weight layouts converted by
// weights_from_torch_conv2d / weights_from_torch_conv_transpose2d.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include <fstream>
#include <string>

#include <scatterconv/scatterconv.hpp>

using namespace scatterconv;

namespace {

std::string g_cases;

struct Case {
  std::string op;
  int b, h, w, cin, cout, has_bias;
  Conv2dParams p;
  SparseTensor<double> input;
  std::vector<double> weight, bias;
  int ob, oh, ow, oc;
  std::vector<double> output;  // NHWC
};

void expect(std::istream& in, const std::string& word) {
  std::string got;
  in >> got;
  if (got != word) throw std::runtime_error("cases file: expected '" + word + "', got '" + got + "'");
}

bool read_case(std::istream& in, Case& c) {
  std::string word;
  if (!(in >> word)) return false;
  if (word != "case") throw std::runtime_error("cases file: expected 'case', got '" + word + "'");
  in >> c.op >> c.b >> c.h >> c.w >> c.cin >> c.cout >> c.p.kernel[0] >> c.p.kernel[1] >> c.p.stride[0] >>
      c.p.stride[1] >> c.p.padding[0] >> c.p.padding[1] >> c.p.dilation[0] >> c.p.dilation[1] >> c.has_bias;
  c.input = {};
  c.input.batch = c.b;
  c.input.height = c.h;
  c.input.width = c.w;
  c.input.channels = c.cin;
  int64_t n;
  expect(in, "sites");
  in >> n;
  for (int64_t i = 0; i < n; ++i) {
    int32_t bb, yy, xx;
    in >> bb >> yy >> xx;
    c.input.coords.insert(c.input.coords.end(), {bb, yy, xx});
    for (int k = 0; k < c.cin; ++k) {
      double v;
      in >> v;
      c.input.features.push_back(v);
    }
  }
  size_t count;
  expect(in, "weight");
  in >> count;
  c.weight.resize(count);
  for (auto& v : c.weight) in >> v;
  expect(in, "bias");
  in >> count;
  c.bias.resize(count);
  for (auto& v : c.bias) in >> v;
  expect(in, "output");
  in >> c.ob >> c.oh >> c.ow >> c.oc;
  c.output.resize(size_t(c.ob) * c.oh * c.ow * c.oc);
  for (auto& v : c.output) in >> v;
  if (!in) throw std::runtime_error("cases file: truncated");
  return true;
}

}  // namespace

TEST_CASE("scatter operators equal PyTorch's dense layers at their sites, and bias elsewhere") {
  std::ifstream in(g_cases);
  REQUIRE(in.good());
  Case c;
  int cases = 0;
  while (read_case(in, c)) {
    ++cases;
    INFO("case " << cases << ": " << c.op << " " << c.b << "x" << c.h << "x" << c.w << " cin " << c.cin << " cout "
                 << c.cout << " k " << c.p.kernel[0] << "x" << c.p.kernel[1] << " s " << c.p.stride[0] << ","
                 << c.p.stride[1] << " p " << c.p.padding[0] << "," << c.p.padding[1] << " d " << c.p.dilation[0]
                 << "," << c.p.dilation[1] << " sites " << c.input.num_sites());
    const int kh = c.p.kernel[0], kw = c.p.kernel[1];
    const double* bias = c.has_bias ? c.bias.data() : nullptr;
    SparseTensor<double> out;
    if (c.op == "transposed") {
      const auto w = weights_from_torch_conv_transpose2d(c.weight.data(), c.cin, c.cout, kh, kw);
      out = cpu::sparse_conv_transpose2d(c.input, w.data(), bias, c.cout, c.p);
    } else {
      const auto w = weights_from_torch_conv2d(c.weight.data(), c.cout, c.cin, kh, kw);
      out = c.op == "sparse" ? cpu::sparse_conv2d(c.input, w.data(), bias, c.cout, c.p)
                             : cpu::submanifold_conv2d(c.input, w.data(), bias, c.cout, c.p);
    }
    REQUIRE(out.height == c.oh);
    REQUIRE(out.width == c.ow);
    std::vector<uint8_t> is_site(size_t(c.ob) * c.oh * c.ow, 0);
    for (int64_t r = 0; r < out.num_sites(); ++r) {
      const size_t pix = (size_t(out.coords[3 * r]) * c.oh + out.coords[3 * r + 1]) * c.ow + out.coords[3 * r + 2];
      is_site[pix] = 1;
      for (int o = 0; o < c.cout; ++o)
        REQUIRE(out.features[size_t(r) * c.cout + o] == Approx(c.output[pix * c.oc + o]).epsilon(1e-11).margin(1e-11));
    }
    // A position no active input reaches holds bias alone in the dense output. (Submanifold
    // output sites are a subset of the reached positions, so this holds for it only at
    // positions no input reaches; those are exactly where the dense output is the bias.)
    if (c.op != "submanifold")
      for (size_t pix = 0; pix < is_site.size(); ++pix)
        if (!is_site[pix])
          for (int o = 0; o < c.cout; ++o) REQUIRE(c.output[pix * c.oc + o] == (c.has_bias ? c.bias[size_t(o)] : 0.0));
  }
  REQUIRE(cases == 60);
}

int main(int argc, char** argv) {
  Catch::Session session;
  using namespace Catch::clara;
  auto cli = session.cli() | Opt(g_cases, "file")["--cases"]("cases written by make_cases.py");
  session.cli(cli);
  if (const int rc = session.applyCommandLine(argc, argv)) return rc;
  if (g_cases.empty()) {
    std::cerr << "test_torch_reference: --cases FILE is required\n";
    return 2;
  }
  return session.run();
}
