// π^D model: masked agents have no influence (bit-identical outputs), visible agents do, gradients
// match finite differences, the action space encodes/decodes labels, the frozen file round-trips
// and damaged files are refused.
#include "common/driving/policy_file.h"

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "common/sim/fake_simulator.h"

namespace rdar::driving {
namespace {

std::vector<scene::Scene> FakeScenes(int n, uint64_t seed) {
  sim::SimOptions so;
  auto sim = sim::FakeSimulator::Create(so).value();
  std::vector<scene::Scene> out;
  auto r = sim->Reset({"fake", seed});
  EXPECT_TRUE(r.ok()) << r.status();
  out.push_back(r->scene);
  while (static_cast<int>(out.size()) < n) {
    auto s = sim->Step(r->expert_action);
    EXPECT_TRUE(s.ok());
    r = std::move(s);
    out.push_back(r->scene);
    if (r->done) r = sim->Reset({"fake", ++seed});
  }
  return out;
}

std::shared_ptr<const DrivingModel> SmallModel(int blocks = 1, sim::IdmParams idm = {}) {
  DrivingModelOptions o;
  o.idm = idm;
  o.d_model = 16;
  o.heads = 2;
  o.mlp_hidden = 24;
  o.head_hidden = 24;
  o.self_blocks = blocks;
  o.init_seed = 7;
  return DrivingModel::Create(o, scene::SceneSpec{}).value();
}

std::vector<float> Logits(const DrivingModel& m, const nn::Params<float>& p, const std::vector<const scene::Scene*>& s) {
  nn::MatF l;
  m.Forward<float>(p, m.Pack<float>(s), &l, nullptr);
  return std::vector<float>(l.data(), l.data() + l.size());
}

TEST(DrivingModel, MaskedAgentHasNoEffectBitIdentical) {
  auto model = SmallModel(2);
  nn::Params<float> p = model->InitParams();
  auto scenes = FakeScenes(3, 1);
  const scene::Scene& base = scenes[0];
  ASSERT_GE(base.num_agents(), 4);
  std::vector<int> present;
  for (int i = 0; i < 128; ++i)
    if (base.agent_mask[i]) present.push_back(i);
  // Hide the first two present agents.
  std::vector<int> visible(present.begin() + 2, present.end());
  scene::Scene hidden = ApplyVisibility(base, visible);
  const auto ref = Logits(*model, p, {&hidden});
  const auto ref_batched = Logits(*model, p, {&scenes[1], &hidden, &scenes[2]});
  // Rewrite every feature of the hidden slots (and of empty slots) with garbage.
  scene::Scene garbage = hidden;
  const int ad = model->spec().agent_dim();
  for (int i = 0; i < 128; ++i) {
    if (garbage.agent_mask[i]) continue;
    for (int f = 0; f < ad; ++f) garbage.agent(i, ad)[f] = 1e3f * std::sin(1.0f + i * 13 + f);
  }
  const auto got = Logits(*model, p, {&garbage});
  const auto got_batched = Logits(*model, p, {&scenes[1], &garbage, &scenes[2]});
  ASSERT_EQ(ref.size(), got.size());
  EXPECT_EQ(0, std::memcmp(ref.data(), got.data(), ref.size() * sizeof(float)));
  EXPECT_EQ(0, std::memcmp(ref_batched.data(), got_batched.data(), ref_batched.size() * sizeof(float)));
  // Through the seam too.
  auto pol = NeuralDrivingPolicy::Create(model, p).value();
  std::vector<ActionProbs> a, b;
  ASSERT_TRUE(pol->Distribution({&hidden}, &a).ok());
  ASSERT_TRUE(pol->Distribution({&garbage}, &b).ok());
  EXPECT_EQ(0, std::memcmp(a[0].data(), b[0].data(), a[0].size() * sizeof(float)));
  // A visible agent does matter: moving it changes the output (so the test above can fail).
  scene::Scene moved = hidden;
  moved.agent(visible[0], ad)[scene::kAgX] += 3.f;
  const auto changed = Logits(*model, p, {&moved});
  EXPECT_NE(0, std::memcmp(ref.data(), changed.data(), ref.size() * sizeof(float)));
  // And hiding agents changes it as well.
  const auto full = Logits(*model, p, {&base});
  EXPECT_NE(0, std::memcmp(ref.data(), full.data(), ref.size() * sizeof(float)));
}

// The FLOP count behind attribution's complexity figure: every weight is used at least once per
// scene (≥ 2 FLOPs per parameter, up to the biases and norms), the token-wise parts grow linearly
// with the agents and attention quadratically.
TEST(DrivingModel, ForwardFlopsCountTheArchitecture) {
  auto m = SmallModel(2);
  const double params = static_cast<double>(m->layout()->size());
  EXPECT_GT(m->ForwardFlops(1, 1), 1.5 * params);
  EXPECT_LT(m->ForwardFlops(1, 1), 2.0 * params * 4);  // 4 tokens at most touch each weight
  const double d1 = m->ForwardFlops(33, 16) - m->ForwardFlops(32, 16), d2 = m->ForwardFlops(65, 16) - m->ForwardFlops(64, 16);
  EXPECT_GT(d1, 0);
  EXPECT_GT(d2, d1);  // the T² attention term
  // Exactly: d2 − d1 = blocks · 4 · d · (2 T₆₄ − 2 T₃₂) with T = 2 + agents + roads = 2 · 4 · 16 · 64.
  EXPECT_NEAR(d2 - d1, 2 * 4 * 16 * (2.0 * 32), 1e-6);
}

TEST(DrivingModel, GradientMatchesFiniteDifferences) {
  auto model = SmallModel(1);
  nn::Params<double> p = model->InitParams().Cast<double>();
  auto scenes = FakeScenes(2, 3);
  std::vector<const scene::Scene*> sp = {&scenes[0], &scenes[1]};
  scenes[1] = ApplyVisibility(scenes[1], {});  // one scene without agents
  const auto in = model->Pack<double>(sp);
  nn::MatD w = nn::MatD::Random(2, model->num_actions());
  auto loss = [&](const nn::Params<double>& q) {
    nn::MatD l;
    model->Forward<double>(q, in, &l, nullptr);
    return (l.array() * w.array()).sum();
  };
  DrivingModel::Cache<double> cache;
  nn::MatD l;
  model->Forward<double>(p, in, &l, &cache);
  nn::Params<double> g(model->layout());
  model->Backward<double>(p, cache, w, &g);
  std::mt19937_64 rng(5);
  int checked = 0;
  for (const auto& t : model->layout()->tensors()) {
    for (int k = 0; k < 3; ++k) {
      const size_t i = t.offset + rng() % t.size();
      nn::Params<double> a = p, b = p;
      const double h = 1e-5;
      a.values()[i] += h;
      b.values()[i] -= h;
      const double num = (loss(a) - loss(b)) / (2 * h);
      EXPECT_NEAR(g.values()[i], num, 1e-5 + 1e-4 * std::abs(num)) << t.name;
      ++checked;
    }
  }
  EXPECT_GT(checked, 30);
}

TEST(DrivingModel, TargetsAndActions) {
  auto model = SmallModel();
  auto scenes = FakeScenes(1, 2);
  const scene::Scene& s = scenes[0];
  const double kref = ReferenceCurvature(s, model->options().actions);
  std::vector<float> t(model->num_actions());
  model->EncodeTarget(s, {0.55, kref + 0.02}, t.data());
  double sum = 0, ea = 0, ek = 0;
  for (int i = 0; i < model->num_actions(); ++i) {
    sum += t[i];
    const sim::Action a = model->ActionOf(s, i);
    ea += t[i] * a.accel;
    ek += t[i] * a.curvature;
  }
  EXPECT_NEAR(sum, 1.0, 1e-6);
  EXPECT_NEAR(ea, 0.55, 1e-5);  // two-hot: the expectation reproduces the label
  EXPECT_NEAR(ek, kref + 0.02, 1e-5);
  // Out-of-range labels go to the end bins.
  model->EncodeTarget(s, {-20, kref}, t.data());
  EXPECT_NEAR(model->ActionOf(s, static_cast<int>(std::max_element(t.begin(), t.end()) - t.begin())).accel, -7.0, 1e-9);
}

TEST(DrivingModel, LocalMeanDecodeRecoversTheLabelAndIgnoresAFarMode) {
  auto model = SmallModel();
  auto scenes = FakeScenes(1, 2);
  const scene::Scene& s = scenes[0];
  const double kref = ReferenceCurvature(s, model->options().actions);
  // A sharp two-hot distribution (the training target of accel 0.55, curvature offset +0.02)
  // plus a second mode far away (hard brake): the mode bin alone is off by a bin's fraction, the
  // local mean around it gives the label back; the far mode does not pull it.
  ActionProbs p(model->num_actions());
  model->EncodeTarget(s, {0.55, kref + 0.02}, p.data());
  for (float& x : p) x *= 0.75f;
  ActionProbs brake(model->num_actions());
  model->EncodeTarget(s, {-7.0, kref}, brake.data());
  for (size_t i = 0; i < p.size(); ++i) p[i] += 0.25f * brake[i];
  const int mode = Choose(p, ActionChoice::kMode, nullptr);
  const sim::Action bin = model->ActionOf(s, mode);
  EXPECT_GT(std::abs(bin.accel - 0.55) + std::abs(bin.curvature - kref - 0.02), 0.05);
  const sim::Action a = model->Decode(s, p, mode);
  EXPECT_NEAR(a.accel, 0.55, 1e-5);
  EXPECT_NEAR(a.curvature, kref + 0.02, 1e-5);
  // decode: bin is the bin itself.
  DrivingModelOptions o = model->options();
  o.decode = "bin";
  auto binned = DrivingModel::Create(o, scene::SceneSpec{}).value();
  EXPECT_EQ(binned->Decode(s, p, mode).accel, bin.accel);
  EXPECT_EQ(binned->Decode(s, p, mode).curvature, bin.curvature);
  o.decode = "nearest";
  EXPECT_FALSE(o.Validate().ok());
}

TEST(DrivingModel, ReferenceCurvatureFollowsARightBend) {
  scene::SceneSpec spec;
  scene::Scene s = scene::Scene::Empty(spec);
  s.ego[scene::kEgoLength] = 4.5f;
  s.ego[scene::kEgoSpeed] = 10.f;
  const double R = 30.0;  // circle of radius 30 m to the right, starting at the front bumper
  for (int k = 0; k < spec.route_points; ++k) {
    const double arc = 100.0 * k / (spec.route_points - 1), th = arc / R;
    s.route[2 * k] = static_cast<float>(2.25 + R * std::sin(th));
    s.route[2 * k + 1] = static_cast<float>(-R * (1 - std::cos(th)));
    s.route_mask[k] = 1;
  }
  // The bend begins at the front bumper, the centre is still on the straight: pure pursuit turns
  // into it, at most with its curvature.
  const double k = ReferenceCurvature(s, ActionSpaceOptions{});
  EXPECT_LT(k, 0.0);
  EXPECT_GT(k, -1.5 / R);
}

TEST(DrivingModel, ReferenceCurvatureIsTheTurnItselfWhenTheEgoIsOnThePath) {
  // The centre on a circle of radius R, heading along it: pure pursuit to a point on the circle
  // gives -1/R exactly; the reference interpolates that point between route points 5 m apart.
  scene::SceneSpec spec;
  for (const double R : {8.0, 12.0, 30.0}) {
    scene::Scene s = scene::Scene::Empty(spec);
    s.ego[scene::kEgoLength] = 4.5f;
    s.ego[scene::kEgoSpeed] = 6.f;
    const double th0 = std::atan2(2.25, R);  // the front's projection on the circle
    for (int k = 0; k < spec.route_points; ++k) {
      const double th = th0 + 100.0 * k / (spec.route_points - 1) / R;
      if (th > M_PI) break;
      s.route[2 * k] = static_cast<float>(R * std::sin(th));
      s.route[2 * k + 1] = static_cast<float>(-R * (1 - std::cos(th)));
      s.route_mask[k] = 1;
    }
    EXPECT_NEAR(ReferenceCurvature(s, ActionSpaceOptions{}), -1.0 / R, 0.15 / R) << "R = " << R;  // R = 8: -0.138
  }
}

// An empty scene with an ego of 4.5 m at `speed` (limit 13.9 m/s); `straight` adds a straight
// route from the front bumper 100 m ahead.
scene::Scene EgoScene(const scene::SceneSpec& spec, float speed, bool straight) {
  scene::Scene s = scene::Scene::Empty(spec);
  s.ego[scene::kEgoLength] = 4.5f;
  s.ego[scene::kEgoSpeed] = speed;
  s.ego[scene::kEgoAllowedSpeed] = 13.9f;
  for (int k = 0; straight && k < spec.route_points; ++k) {
    s.route[2 * k] = static_cast<float>(2.25 + 100.0 * k / (spec.route_points - 1));
    s.route_mask[k] = 1;
  }
  return s;
}

TEST(DrivingModel, InteractionFeaturesSeeOnlyVisibleLeaderAndCrossers) {
  scene::SceneSpec spec;
  scene::Scene s = EgoScene(spec, 10.f, true);
  auto put = [&](int slot, float x, float y, float vx, float vy) {
    float* f = s.agent(slot, spec.agent_dim());
    f[scene::kAgX] = x;
    f[scene::kAgY] = y;
    f[scene::kAgCosH] = 1.f;
    f[scene::kAgVx] = vx;
    f[scene::kAgVy] = vy;
    f[scene::kAgLength] = 4.f;
    f[scene::kAgWidth] = 1.8f;
    f[scene::kAgType0] = 1.f;
  };
  const InteractionFeatures free_road = ComputeInteractionFeatures(s);
  EXPECT_EQ(free_road.v[0], 0.f);
  EXPECT_GT(free_road.v[5], 0.f);  // IDM accelerates below the limit
  put(3, 14.25f, 0.3f, 0.f, 0.f);    // stopped car 12 m past the front bumper (gap 12 - 2 = 10 m)
  put(9, 22.f, 6.f, 0.f, -3.f);      // pedestrian-like crosser 6 m left moving right
  // Hidden: features are exactly those of the empty scene.
  const InteractionFeatures hidden = ComputeInteractionFeatures(s);
  EXPECT_EQ(std::memcmp(hidden.v, free_road.v, sizeof(hidden.v)), 0);
  s.agent_mask[3] = 1;
  const InteractionFeatures lead = ComputeInteractionFeatures(s);
  EXPECT_EQ(lead.v[0], 1.f);
  EXPECT_NEAR(lead.v[1] * 20.f, 10.f, 0.05f);
  EXPECT_NEAR(lead.v[3] * 10.f, 10.f, 1e-4f);  // closing speed
  EXPECT_LT(lead.v[5] * 3.f, -4.f);              // IDM asks for hard braking
  EXPECT_EQ(lead.v[7], 0.f);
  s.agent_mask[9] = 1;
  const InteractionFeatures both = ComputeInteractionFeatures(s);
  EXPECT_EQ(both.v[7], 1.f);
  EXPECT_NEAR(both.v[8] * 20.f, 22.f - 2.25f, 0.05f);
  EXPECT_NEAR(both.v[9] * 3.f, (6.f - 1.6f - 0.9f) / 3.f, 1e-3f);
}

// The IDM feature is the shared law (sim/driving_rules.h) under the model's own parameters.
TEST(DrivingModel, InteractionFeaturesFollowTheModelsIdmParameters) {
  scene::SceneSpec spec;
  scene::Scene s = EgoScene(spec, 10.f, true);
  float* f = s.agent(3, spec.agent_dim());
  f[scene::kAgX] = 24.25f;  // 20 m gap ahead of the front bumper, standing
  f[scene::kAgCosH] = 1.f;
  f[scene::kAgLength] = 4.f;
  f[scene::kAgWidth] = 1.8f;
  f[scene::kAgType0] = 1.f;
  s.agent_mask[3] = 1;
  sim::IdmParams p;
  const InteractionFeatures base = ComputeInteractionFeatures(s, {}, p);
  ASSERT_EQ(base.v[0], 1.f);
  const double gap = base.v[1] * 20.0, v0 = std::max(1.f, s.ego[scene::kEgoAllowedSpeed]);
  const double want = std::clamp(sim::IdmAccel(p, 10.0, v0, gap, 0.0, p.min_gap_m), -8.0, 2.0) / 3.0;
  EXPECT_NEAR(base.v[5], want, 1e-3);
  p.time_headway_s = 0.5;  // a shorter headway brakes less for the same gap
  EXPECT_GT(ComputeInteractionFeatures(s, {}, p).v[5], base.v[5]);
}

// The driving rules travel with the model: a file records its IDM parameters and loads them back.
TEST(DrivingPolicyFile, RecordsItsIdmParameters) {
  sim::IdmParams idm;
  idm.time_headway_s = 1.7;
  idm.min_gap_m = 3.0;
  auto model = SmallModel(1, idm);
  const std::string dir = std::string(RDAR_BINARY_DIR) + "/driving_model_test";
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/pi_d_idm.bin";
  ASSERT_TRUE(SaveDrivingPolicy(*model, model->InitParams(), path).ok());
  auto loaded = LoadNeuralDrivingPolicy(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_TRUE((*loaded)->model().options().idm == idm) << (*loaded)->model().options().idm.ToString();
}

TEST(DrivingPolicyFile, RoundTripAndRefusals) {
  auto model = SmallModel();
  nn::Params<float> p = model->InitParams();
  const std::string dir = std::string(RDAR_BINARY_DIR) + "/driving_model_test";
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/pi_d.bin";
  ASSERT_TRUE(SaveDrivingPolicy(*model, p, path).ok());
  auto loaded = LoadNeuralDrivingPolicy(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ((*loaded)->arch_hash(), model->arch_hash());
  auto scenes = FakeScenes(2, 4);
  std::vector<ActionProbs> a, b;
  auto orig = NeuralDrivingPolicy::Create(model, p).value();
  ASSERT_TRUE(orig->Distribution({&scenes[0], &scenes[1]}, &a).ok());
  ASSERT_TRUE((*loaded)->Distribution({&scenes[0], &scenes[1]}, &b).ok());
  EXPECT_EQ(a, b);
  ASSERT_TRUE(LoadDrivingPolicy(path).ok());

  std::ifstream in(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), {});
  auto write = [&](const std::string& name, const std::string& content) {
    std::ofstream(dir + "/" + name, std::ios::binary) << content;
    return dir + "/" + name;
  };
  auto trunc = LoadDrivingPolicy(write("trunc.bin", bytes.substr(0, bytes.size() / 2)));
  EXPECT_TRUE(trunc.status().IsCorruption()) << trunc.status();
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x40;
  EXPECT_TRUE(LoadDrivingPolicy(write("flip.bin", flipped)).status().IsCorruption());
  EXPECT_TRUE(LoadDrivingPolicy(write("magic.bin", "NOTAMODEL" + bytes)).status().IsCorruption());
  EXPECT_TRUE(LoadDrivingPolicy(dir + "/missing.bin").status().IsNotFound());
  scene::SceneSpec other;
  other.max_agents = 64;
  EXPECT_TRUE(LoadDrivingPolicy(path, other).status().IsMismatch());
  // A wrong-size scene is refused by Distribution.
  scene::Scene small = scene::Scene::Empty(other);
  EXPECT_TRUE((*loaded)->Distribution({&small}, &a).IsMismatch());
}

// A pedestrian waiting at the inside corner of a tight right turn is not a leader (SUMO's driver
// passes it; treating it as one deadlocked π^D there), one on the path is, and so is a car at the
// same offset (vehicles keep the wider 1.6 m corridor). The scene's route points are 5.3 m apart,
// so this also checks the densified projection: their chords cut the corner by ~0.6 m.
TEST(DrivingModel, InteractionFeaturesPedestrianCorridorOnATightTurn) {
  scene::SceneSpec spec;
  scene::Scene s = EgoScene(spec, 3.f, false);
  const double R = 6.0, arc_end = R * M_PI / 2;  // quarter circle to the right, then straight (−y)
  auto path = [&](double a, double* x, double* y) {
    if (a <= arc_end) {
      *x = 2.25 + R * std::sin(a / R);
      *y = -R * (1 - std::cos(a / R));
    } else {
      *x = 2.25 + R;
      *y = -R - (a - arc_end);
    }
  };
  for (int k = 0; k < spec.route_points; ++k) {
    double x, y;
    path(100.0 * k / (spec.route_points - 1), &x, &y);
    s.route[2 * k] = static_cast<float>(x);
    s.route[2 * k + 1] = static_cast<float>(y);
    s.route_mask[k] = 1;
  }
  auto put = [&](float inside_m, int type) {
    std::fill(s.agents.begin(), s.agents.end(), 0.f);
    std::fill(s.agent_mask.begin(), s.agent_mask.end(), 0);
    // Midway between the first two route points, where their chord cuts the corner most (0.57 m).
    const double th = 0.5 * (100.0 / (spec.route_points - 1)) / R, r = R - inside_m;
    float* f = s.agent(0, spec.agent_dim());
    f[scene::kAgX] = static_cast<float>(2.25 + r * std::sin(th));
    f[scene::kAgY] = static_cast<float>(-R + r * std::cos(th));
    f[scene::kAgCosH] = 1.f;
    f[scene::kAgLength] = type == scene::kTypePedestrian ? 0.3f : 4.f;
    f[scene::kAgWidth] = type == scene::kTypePedestrian ? 0.5f : 1.8f;
    f[scene::kAgType0 + type] = 1.f;
    s.agent_mask[0] = 1;
    return ComputeInteractionFeatures(s);
  };
  const InteractionFeatures corner = put(1.8f, scene::kTypePedestrian);
  EXPECT_EQ(corner.v[0], 0.f) << "lateral " << corner.leader_lat;
  const InteractionFeatures on_path = put(0.3f, scene::kTypePedestrian);
  EXPECT_EQ(on_path.v[0], 1.f);
  EXPECT_NEAR(on_path.leader_lat, -0.3f, 0.4f);  // the spline still errs ~0.35 m where the arc meets the straight
  const InteractionFeatures car = put(1.8f, scene::kTypeCar);
  EXPECT_EQ(car.v[0], 1.f);
  EXPECT_NEAR(car.leader_lat, -1.8f, 0.4f);
}

// The stop-line features: present for a red light (deceleration v²/2d to stop 0.5 m before it)
// and for a stop sign not yet served, absent at green and once the ego has stopped.
TEST(DrivingModel, InteractionFeaturesRightOfWayOnlyFromVisibleConflictingAgents) {
  scene::SceneSpec spec;
  scene::Scene s = EgoScene(spec, 8.f, true);
  s.ego[scene::kEgoJunctionDist] = 20.f;
  float* f = s.agent(3, spec.agent_dim());
  f[scene::kAgX] = 29.f;
  f[scene::kAgY] = 12.f;
  f[scene::kAgCosH] = 0.f;
  f[scene::kAgSinH] = -1.f;
  f[scene::kAgVy] = -6.f;
  f[scene::kAgLength] = 4.5f;
  f[scene::kAgWidth] = 1.8f;
  f[scene::kAgType0 + scene::kTypeCar] = 1.f;
  s.agent_mask[3] = 1;
  s.agent_ids[3] = 3;
  InteractionFeatures in = ComputeInteractionFeatures(s);
  EXPECT_EQ(in.v[13], 0.f) << "not flagged: no right-of-way hold";
  f[scene::kAgConflict] = 1.f;
  in = ComputeInteractionFeatures(s);
  EXPECT_EQ(in.v[13], 1.f);
  EXPECT_LT(in.v[15], 0.f) << "IDM towards the junction entry 20 m ahead at 8 m/s brakes";
  EXPECT_NEAR(in.v[14], 64.0 / 40.0 / 5.0, 1e-5);
  const scene::Scene hidden = ApplyVisibility(s, {});
  EXPECT_EQ(ComputeInteractionFeatures(hidden).v[13], 0.f) << "the hold disappears with the agent";
  s.ego[scene::kEgoJunctionDist] = 45.f;
  EXPECT_EQ(ComputeInteractionFeatures(s).v[13], 0.f) << "entry beyond 40 m";
}

TEST(DrivingModel, InteractionFeaturesStopLine) {
  scene::SceneSpec spec;
  scene::Scene s = EgoScene(spec, 12.f, true);
  s.ego[scene::kEgoStopLineDist] = 20.f;
  auto with = [&](int control, bool stopped) {
    for (int k = 0; k < scene::kNumControls; ++k) s.ego[scene::kEgoControl0 + k] = k == control ? 1.f : 0.f;
    s.ego[scene::kEgoHasStopped] = stopped ? 1.f : 0.f;
    return ComputeInteractionFeatures(s);
  };
  const InteractionFeatures red = with(scene::kCtrlRed, false);
  EXPECT_EQ(red.v[10], 1.f);
  EXPECT_NEAR(red.v[11] * 5.f, 144.f / (2 * 19.5f), 1e-3f);
  EXPECT_LT(red.v[12] * 3.f, -3.f);  // IDM brakes hard for a standing obstacle 19.5 m ahead at 12 m/s
  EXPECT_EQ(with(scene::kCtrlGreen, false).v[10], 0.f);
  EXPECT_EQ(with(scene::kCtrlStopSign, false).v[10], 1.f);
  EXPECT_EQ(with(scene::kCtrlStopSign, true).v[10], 0.f);
  EXPECT_EQ(with(scene::kCtrlNone, false).v[11], 0.f);
}

}  // namespace
}  // namespace rdar::driving

