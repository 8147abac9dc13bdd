// The policy network's own kernels against ATen's: small_bmm (small_matmul.hpp) and the
// dense() kernel choice (model.hpp). Values to rounding, gradients by finite differences.
// Torch first: glog (through torch) defines CHECK, which must give way to Catch's.
#include "model.hpp"
#include "small_matmul.hpp"
#include "fused_adam.hpp"

#undef CHECK
#include <catch2/catch.hpp>

#include <sstream>

using namespace gap::trainer_policy;

namespace {
double max_abs_diff(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }
}  // namespace

TEST_CASE("small_bmm equals torch::bmm, forward and both gradients, on the attention's shapes and odd ones") {
  torch::manual_seed(3);
  // (N, m, k, n): the two products of cpu-small and paper attention, then edge shapes.
  const int64_t shapes[][4] = {{256, 10, 16, 10}, {256, 10, 10, 16}, {256, 5, 16, 5}, {64, 10, 32, 10},
                               {64, 10, 10, 32},  {1, 1, 1, 1},      {3, 64, 64, 64}, {7, 2, 9, 1}};
  for (const auto& s : shapes) {
    INFO("shape " << s[0] << "x" << s[1] << "x" << s[2] << "x" << s[3]);
    // Non-contiguous operands, as the attention passes them (transposed views).
    const torch::Tensor a0 = torch::randn({s[0], s[2], s[1]}).transpose(1, 2).requires_grad_(true);
    const torch::Tensor b0 = torch::randn({s[0], s[2], s[3]}).requires_grad_(true);
    const torch::Tensor g = torch::randn({s[0], s[1], s[3]});
    REQUIRE(small_bmm_applies(a0, b0));
    const torch::Tensor y = small_bmm(a0, b0);
    const torch::Tensor y_ref = torch::bmm(a0, b0);
    CHECK(max_abs_diff(y, y_ref) <= 1e-5 * (1.0 + y_ref.abs().max().item<double>()));
    const auto grads = torch::autograd::grad({y}, {a0, b0}, {g});
    const auto grads_ref = torch::autograd::grad({y_ref}, {a0, b0}, {g});
    for (int i = 0; i < 2; ++i)
      CHECK(max_abs_diff(grads[i], grads_ref[i]) <= 1e-5 * (1.0 + grads_ref[i].abs().max().item<double>()));
  }
}

TEST_CASE("small_bmm's gradient passes a double-precision finite-difference check") {
  torch::manual_seed(4);
  const torch::Tensor a = torch::randn({4, 3, 5}, torch::kDouble).requires_grad_(true);
  const torch::Tensor b = torch::randn({4, 5, 2}, torch::kDouble).requires_grad_(true);
  const torch::Tensor g = torch::randn({4, 3, 2}, torch::kDouble);
  const auto grads = torch::autograd::grad({small_bmm(a, b)}, {a, b}, {g});
  const double eps = 1e-6;
  for (int which = 0; which < 2; ++which) {
    const torch::Tensor x = which == 0 ? a : b;
    const torch::Tensor fd = torch::zeros_like(x);
    for (int64_t i = 0; i < x.numel(); ++i) {
      torch::NoGradGuard ng;
      const double orig = x.view(-1)[i].item<double>();
      x.view(-1)[i] = orig + eps;
      const double up = (small_bmm(a, b) * g).sum().item<double>();
      x.view(-1)[i] = orig - eps;
      const double down = (small_bmm(a, b) * g).sum().item<double>();
      x.view(-1)[i] = orig;
      fd.view(-1)[i] = (up - down) / (2 * eps);
    }
    CHECK(max_abs_diff(grads[static_cast<size_t>(which)], fd) < 1e-6);
  }
}

TEST_CASE("small_bmm declines what it does not handle: wrong ranks, devices' types, large matrices, mismatches") {
  const auto f = torch::randn({2, 3, 4});
  CHECK_FALSE(small_bmm_applies(f, torch::randn({2, 5, 4})));               // inner dimensions differ
  CHECK_FALSE(small_bmm_applies(f, torch::randn({3, 4, 4})));               // batch differs
  CHECK_FALSE(small_bmm_applies(f, torch::randn({2, 4, 65})));              // a matrix too large
  CHECK_FALSE(small_bmm_applies(f.to(torch::kHalf), torch::randn({2, 4, 2}).to(torch::kHalf)));
  CHECK_FALSE(small_bmm_applies(f, torch::randn({2, 4, 2}, torch::kDouble)));  // mixed types
  CHECK_FALSE(small_bmm_applies(f.reshape({24}), torch::randn({2, 4, 2})));
  CHECK_THROWS(small_bmm(f, torch::randn({2, 5, 4})));
}

TEST_CASE("the policy's output and gradients do not depend on the kernel choice beyond rounding") {
  // The same network and batch through every combination of dense kernel and attention
  // product: the kernels are interchangeable, so a checkpoint trained with one runs with any.
  torch::manual_seed(5);
  ModelConfig c = preset_config("cpu-small");
  c.method = Method::kGap;
  c.cameras = {"front", "wrist"};
  c.horizon = 4;
  PolicyNet net(c);
  net->train();
  const int64_t B = 20, H = c.history, C = 2;  // 20 rows: above dense()'s 16-row convolution limit
  NetInputs in;
  in.images = torch::randint(0, 256, {B, H * C * c.image_height * c.image_width * 3}, torch::kUInt8);
  in.state = torch::randn({B, H, 7});
  auto run = [&](DenseKernel k, bool small) {
    set_dense_kernel(k);
    set_small_bmm(small);
    net->zero_grad();
    const torch::Tensor pred = net->forward(in).pred;
    pred.square().sum().backward();
    std::vector<torch::Tensor> out = {pred.detach().clone()};
    for (const auto& p : net->parameters()) out.push_back(p.grad().clone());
    set_dense_kernel(DenseKernel::kAuto);
    set_small_bmm(true);
    return out;
  };
  const auto ref = run(DenseKernel::kBlas, false);
  for (const auto& [k, small] : {std::pair{DenseKernel::kBlas, true}, std::pair{DenseKernel::kOneDnn, false},
                                 std::pair{DenseKernel::kOneDnn, true}}) {
    const auto got = run(k, small);
    REQUIRE(got.size() == ref.size());
    for (size_t i = 0; i < ref.size(); ++i) {
      INFO("tensor " << i << " kernel " << static_cast<int>(k) << " small_bmm " << small);
      CHECK(max_abs_diff(got[i], ref[i]) <= 1e-3 * (1.0 + ref[i].abs().max().item<double>()));
    }
  }
}

TEST_CASE("dense kernel kAuto resolves to the BLAS when it is OpenBLAS, to oneDNN otherwise") {
  set_dense_kernel(DenseKernel::kAuto);
  const DenseKernel k = dense_kernel();
  CHECK(k != DenseKernel::kAuto);
  if (blas_is_openblas()) CHECK(k == DenseKernel::kBlas);
  else if (at::hasMKLDNN()) CHECK(k == DenseKernel::kOneDnn);
  CHECK_FALSE(blas_library().empty());
}

TEST_CASE("adam_step equals torch::optim::Adam: two groups, weight decay, and a checkpoint round trip in between") {
  torch::manual_seed(6);
  auto make_params = [] {
    torch::manual_seed(7);
    return std::vector<torch::Tensor>{torch::randn({33, 17}).requires_grad_(true), torch::randn({40000}).requires_grad_(true),
                                      torch::randn({5}).requires_grad_(true)};
  };
  for (const double wd : {0.0, 0.01}) {
    INFO("weight decay " << wd);
    std::vector<torch::Tensor> a = make_params(), b = make_params();
    auto make_opt = [wd](std::vector<torch::Tensor>& ps) {
      std::vector<torch::optim::OptimizerParamGroup> groups;
      groups.emplace_back(std::vector<torch::Tensor>{ps[0], ps[1]},
                          std::make_unique<torch::optim::AdamOptions>(torch::optim::AdamOptions(3e-3).weight_decay(wd)));
      groups.emplace_back(std::vector<torch::Tensor>{ps[2]},
                          std::make_unique<torch::optim::AdamOptions>(torch::optim::AdamOptions(1e-3).weight_decay(wd)));
      return std::make_unique<torch::optim::Adam>(groups, torch::optim::AdamOptions(3e-3));
    };
    auto ref = make_opt(a), ours = make_opt(b);
    auto set_grads = [](std::vector<torch::Tensor>& ps, int step) {
      torch::manual_seed(100 + step);
      for (auto& p : ps) p.mutable_grad() = torch::randn_like(p);
    };
    for (int step = 0; step < 6; ++step) {
      set_grads(a, step);
      set_grads(b, step);
      ref->step();
      adam_step(*ours);
      if (step == 2) {
        // Save ours, load into a fresh libtorch Adam over fresh tensors with our values:
        // the state keys and layout are libtorch's own, so it continues the run.
        torch::serialize::OutputArchive out;
        ours->save(out);
        std::ostringstream ss;
        out.save_to(ss);
        std::vector<torch::Tensor> c;
        for (auto& p : b) c.push_back(p.detach().clone().requires_grad_(true));
        auto reloaded = make_opt(c);
        torch::serialize::InputArchive in;
        std::istringstream is(ss.str());
        in.load_from(is);
        reloaded->load(in);
        b = c;
        ours = std::move(reloaded);
      }
    }
    for (size_t i = 0; i < a.size(); ++i) {
      INFO("parameter " << i);
      CHECK(max_abs_diff(a[i], b[i]) <= 1e-6 * (1.0 + a[i].abs().max().item<double>()));
    }
  }
}

TEST_CASE("adam_step falls back to libtorch's step where it does not apply") {
  torch::Tensor p = torch::randn({4, 6}).t().requires_grad_(true);  // not contiguous
  torch::Tensor q = p.detach().clone().requires_grad_(true);
  torch::optim::Adam o1({p}, torch::optim::AdamOptions(1e-2)), o2({q}, torch::optim::AdamOptions(1e-2));
  for (int k = 0; k < 3; ++k) {
    p.mutable_grad() = torch::ones_like(p) * (k + 1);
    q.mutable_grad() = torch::ones_like(q) * (k + 1);
    adam_step(o1);
    o2.step();
  }
  CHECK(torch::equal(p, q));
  torch::Tensor r = torch::randn({3}).requires_grad_(true);
  torch::optim::Adam o3({r}, torch::optim::AdamOptions(1e-2).amsgrad(true));
  r.mutable_grad() = torch::ones_like(r);
  adam_step(o3);  // amsgrad: libtorch's own step, which keeps max_exp_avg_sq
  CHECK(o3.state().size() == 1);
}
