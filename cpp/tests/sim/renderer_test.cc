// Offscreen rendering: every task's "view" camera gives a full-size, non-blank frame in which the
// robot moves between states; PNG files round-trip; recording leaves an evaluation's numbers
// unchanged. OSMesa (llvmpipe) must work here: a context that cannot be created fails the test.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <set>

#include "eval/evaluation.h"
#include "png_io.h"
#include "policy/policy.h"
#include "recorder.h"
#include "renderer.h"
#include "tasks.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;

int DistinctColours(const RgbImage& im) {
  std::set<uint32_t> colours;
  for (size_t i = 0; i < im.rgb.size(); i += 3) {
    colours.insert(im.rgb[i] << 16 | im.rgb[i + 1] << 8 | im.rgb[i + 2]);
  }
  return static_cast<int>(colours.size());
}

// The share of pixels taken by the most common colour.
double DominantShare(const RgbImage& im) {
  std::map<uint32_t, int> counts;
  int best = 0;
  for (size_t i = 0; i < im.rgb.size(); i += 3) {
    best = std::max(best, ++counts[im.rgb[i] << 16 | im.rgb[i + 1] << 8 | im.rgb[i + 2]]);
  }
  return static_cast<double>(best) / (im.width * im.height);
}

int ChangedPixels(const RgbImage& a, const RgbImage& b) {
  int changed = 0;
  for (size_t i = 0; i < a.rgb.size(); i += 3) {
    if (a.rgb[i] != b.rgb[i] || a.rgb[i + 1] != b.rgb[i + 1] || a.rgb[i + 2] != b.rgb[i + 2]) {
      ++changed;
    }
  }
  return changed;
}

class RendererTest : public ::testing::TestWithParam<std::string> {};

TEST_P(RendererTest, ViewIsFullSizeNotBlankAndShowsTheRobotMove) {
  auto env = MakeEnv(GetParam(), {});
  auto* menv = dynamic_cast<MujocoEnv*>(env.get());
  ASSERT_NE(menv, nullptr);
  auto teacher = MakeTeacher(GetParam(), env->num_options());
  env->set_horizon(env->eval_horizon());
  env->Reset(3);
  Renderer renderer(menv->model(), 320, 240, "view");
  const RgbImage first = renderer.Render(menv->data());
  ASSERT_EQ(first.width, 320);
  ASSERT_EQ(first.height, 240);
  ASSERT_EQ(first.rgb.size(), 320u * 240u * 3u);
  EXPECT_GE(DistinctColours(first), 20);
  EXPECT_LT(DominantShare(first), 0.9);

  // The same state renders the same frame, and rendering leaves the state alone.
  EnvSnapshot before, after;
  env->Save(&before);
  EXPECT_EQ(ChangedPixels(first, renderer.Render(menv->data())), 0);
  env->Save(&after);
  EXPECT_EQ(before.sim, after.sim);

  // 20 teacher steps move the lift and arm (drawer), the rod (push) or the base (nav).
  TeacherPolicy policy(*teacher);
  Rng rng(0);
  std::vector<float> a(env->action_dim());
  for (int i = 0; i < 20 && !env->done(); ++i) {
    policy.Act(*env, rng, a.data());
    env->Step(a.data());
  }
  const RgbImage& later = renderer.Render(menv->data());
  EXPECT_GT(ChangedPixels(first, later), 50) << GetParam();
}

INSTANTIATE_TEST_SUITE_P(Tasks, RendererTest, ::testing::Values("drawer", "push", "nav"));

TEST(RendererTest, FullSizeFrameTime) {
  auto env = MakeEnv("drawer", {});
  auto* menv = dynamic_cast<MujocoEnv*>(env.get());
  env->Reset(0);
  Renderer renderer(menv->model(), 640, 480, "view");
  renderer.Render(menv->data());
  const auto t0 = std::chrono::steady_clock::now();
  const int n = 10;
  for (int i = 0; i < n; ++i) renderer.Render(menv->data());
  const double ms =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() * 1e3 / n;
  std::printf("640x480 drawer frame: %.1f ms\n", ms);
  EXPECT_LT(ms, 1000.0);
}

TEST(RendererTest, BadCameraAndSizeThrow) {
  auto env = MakeEnv("drawer", {});
  const mjModel* m = dynamic_cast<MujocoEnv*>(env.get())->model();
  EXPECT_THROW(
      {
        try {
          Renderer r(m, 64, 48, "nope");
        } catch (const std::runtime_error& e) {
          EXPECT_STREQ(e.what(), "camera 'nope' not found in model");
          throw;
        }
      },
      std::runtime_error);
  EXPECT_THROW(Renderer(m, 0, 48, "view"), std::runtime_error);
}

TEST(PngTest, WriteThenReadBack) {
  RgbImage im;
  im.width = 37;
  im.height = 21;
  im.rgb.resize(37 * 21 * 3);
  for (size_t i = 0; i < im.rgb.size(); ++i) im.rgb[i] = static_cast<uint8_t>(i * 7 % 251);
  const fs::path path = fs::temp_directory_path() / "critiq_png_test.png";
  WritePng(path.string(), im);
  const RgbImage back = ReadPng(path.string());
  EXPECT_EQ(back.width, 37);
  EXPECT_EQ(back.height, 21);
  EXPECT_EQ(back.rgb, im.rgb);
  fs::remove(path);
  EXPECT_THROW(ReadPng(path.string()), std::runtime_error);
  im.rgb.pop_back();
  EXPECT_THROW(WritePng(path.string(), im), std::runtime_error);
}

// Recording through the evaluation callbacks: the frames are there, the numbers unchanged.
TEST(RecorderTest, WritesFramesAndLeavesTheEvaluationUnchanged) {
  const fs::path dir = fs::temp_directory_path() / "critiq_recorder_test";
  fs::remove_all(dir);
  auto env = MakeEnv("push", {});
  auto teacher = MakeTeacher("push", env->num_options());
  TeacherPolicy policy(*teacher);
  EvalOptions opt;
  opt.episodes = 3;
  opt.seed = 11;
  const EvalResult plain = Evaluate(*env, policy, opt);

  RecordOptions rec;
  rec.dir = dir.string();
  rec.episodes = 2;
  rec.every = 4;
  rec.width = 160;
  rec.height = 120;
  rec.mp4 = false;
  EpisodeRecorder recorder(*dynamic_cast<MujocoEnv*>(env.get()), rec);
  std::vector<int> lengths;
  opt.on_reset = [&](int ep, const Env&) { recorder.OnReset(ep); };
  opt.on_step = [&](int ep, const Env& e, const float*, const StepResult&) {
    recorder.OnStep(ep);
    if (e.done()) lengths.push_back(e.steps());
  };
  const EvalResult recorded = Evaluate(*env, policy, opt);
  EXPECT_EQ(recorded.success_rate, plain.success_rate);
  EXPECT_EQ(recorded.mean_return, plain.mean_return);
  EXPECT_EQ(recorded.mean_length, plain.mean_length);
  EXPECT_EQ(recorded.env_steps, plain.env_steps);

  ASSERT_EQ(lengths.size(), 3u);
  int expected = 0;
  for (int ep = 0; ep < 2; ++ep) {
    // The reset frame, every 4th step, and the final one.
    const int frames = 1 + lengths[ep] / 4 + (lengths[ep] % 4 != 0);
    expected += frames;
    char name[64];
    std::snprintf(name, sizeof(name), "episode_%03d/frame_%04d.png", ep, frames - 1);
    EXPECT_TRUE(fs::exists(dir / name)) << name;
    std::snprintf(name, sizeof(name), "episode_%03d/frame_%04d.png", ep, frames);
    EXPECT_FALSE(fs::exists(dir / name)) << name;
  }
  EXPECT_EQ(recorder.frames(), expected);
  EXPECT_FALSE(fs::exists(dir / "episode_002"));
  const RgbImage frame = ReadPng((dir / "episode_000/frame_0000.png").string());
  EXPECT_EQ(frame.width, 160);
  EXPECT_EQ(frame.height, 120);

  // A second recorder into the same folder refuses unless told to overwrite.
  EXPECT_THROW(EpisodeRecorder(*dynamic_cast<MujocoEnv*>(env.get()), rec), std::runtime_error);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace critiq
