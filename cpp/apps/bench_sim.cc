// build/bench_sim: env steps (random actions, both observations read every step) against raw
// mj_step replaying the same controls from the same start states, over the same physics steps.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "cli.h"
#include "env.h"
#include "io/live_file.h"
#include "tasks.h"

namespace {
double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}
}  // namespace

int main(int argc, char** argv) {
  using namespace critiq;
  CLI::App app("Time env steps against raw mj_step over the same physics steps.");
  std::string task, models;
  int steps = 5000, repeats = 3, options = 0;
  app.add_option("--task", task, "task")->required()->check(CLI::IsMember(TaskNames()));
  app.add_option("--steps", steps, "env steps per timing")->check(CLI::Range(1, 100000000))->capture_default_str();
  app.add_option("--repeats", repeats, "timings of each kind (the fastest counts)")->check(CLI::Range(1, 100))->capture_default_str();
  app.add_option("--options", options, "number of options (0: task default)")->capture_default_str();
  app.add_option("--models", models, "models directory");

  return RunMain(app, argc, argv, [&]() {
    EnvOptions eo;
    eo.options = options;
    eo.models_dir = models;
    auto env_base = MakeEnv(task, eo);
    auto* env = dynamic_cast<MujocoEnv*>(env_base.get());
    if (!env) throw std::runtime_error("bench_sim: '" + task + "' is not a MuJoCo task");
    const mjModel* m = env->model();
    const int nu = m->nu, fs = env->frame_skip();

    // One recorded run: the controls after each env step and the state of each episode start.
    std::vector<double> ctrl(static_cast<size_t>(steps) * nu);
    std::vector<int> reset_at;
    std::vector<EnvSnapshot> starts;
    std::vector<float> action(env->action_dim());
    TeacherObs tobs;
    StudentObs sobs;
    double best_env = 1e30, best_ungated = 1e30, best_raw = 1e30;
    bool same = true;
    int64_t gated_steps = 0, substeps = 0;  // over the gated runs
    for (int rep = 0; rep < repeats; ++rep) {
      // The env twice, with the contact gate (the default) and without; the same actions and
      // episodes, so the same states bit for bit, and the gated run records the controls.
      EnvSnapshot end_gated;
      for (const bool gate : {true, false}) {
        env->set_contact_gate(gate);
        Rng rng(1);
        reset_at.clear();
        starts.clear();
        uint64_t episode = 0;
        const int64_t gated0 = env->gated_substeps(), substeps0 = env->substeps();
        auto t0 = std::chrono::steady_clock::now();
        env->Reset(episode++);
        reset_at.push_back(0);
        starts.emplace_back();
        env->Save(&starts.back());
        for (int i = 0; i < steps; ++i) {
          for (float& a : action) a = static_cast<float>(rng.Uniform(-1.0, 1.0));
          const StepResult r = env->Step(action.data());
          env->TeacherObservation(&tobs);
          env->StudentObservation(&sobs);
          std::copy(env->data()->ctrl, env->data()->ctrl + nu, ctrl.begin() + size_t(i) * nu);
          if (r.done() && i + 1 < steps) {
            env->Reset(episode++);
            reset_at.push_back(i + 1);
            starts.emplace_back();
            env->Save(&starts.back());
          }
        }
        double& best = gate ? best_env : best_ungated;
        best = std::min(best, Seconds(t0));
        if (gate) {
          gated_steps += env->gated_substeps() - gated0;
          substeps += env->substeps() - substeps0;
          env->Save(&end_gated);
        } else {
          EnvSnapshot end;
          env->Save(&end);
          same = same && end.sim == end_gated.sim;
        }
      }
      env->set_contact_gate(true);

      UniqueMjData raw(mj_makeData(m));
      const auto t0 = std::chrono::steady_clock::now();
      size_t next = 0;
      for (int i = 0; i < steps; ++i) {
        if (next < reset_at.size() && reset_at[next] == i) {
          MujocoEnv::LoadSimState(m, starts[next].sim, raw.get());
          ++next;
        }
        std::copy(ctrl.begin() + size_t(i) * nu, ctrl.begin() + size_t(i + 1) * nu, raw->ctrl);
        for (int k = 0; k < fs; ++k) mj_step(m, raw.get());
      }
      best_raw = std::min(best_raw, Seconds(t0));
    }
    const double physics = static_cast<double>(steps) * fs;
    // The live file's cost beside the steps it reports: one counter update per chunk of 100
    // env steps (ReTRy's default 2 lanes x 50), timed over many updates.
    double live_s = 1e30;
    {
      const std::string path = std::filesystem::temp_directory_path() / "critiq_bench_live.bin";
      LiveFile live(path, {"round", "env_steps"}, 16);
      LiveCounters lc;
      const int updates = 200000;
      for (int rep = 0; rep < repeats; ++rep) {
        const auto t0 = std::chrono::steady_clock::now();
        for (int i = 0; i < updates; ++i) {
          lc.env_steps = i;
          live.SetCounters(lc);
        }
        live_s = std::min(live_s, Seconds(t0) / updates);
      }
      std::filesystem::remove(path);
    }
    const double live_share = live_s / (100.0 * best_env / steps);
    nlohmann::json j;
    j["task"] = task;
    j["env_steps"] = steps;
    j["physics_steps"] = physics;
    j["frame_skip"] = fs;
    j["episodes"] = reset_at.size();
    j["env_steps_per_s"] = steps / best_env;
    j["env_physics_steps_per_s"] = physics / best_env;
    j["raw_mj_steps_per_s"] = physics / best_raw;
    j["ungated_env_steps_per_s"] = steps / best_ungated;
    j["contact_gate_speedup"] = best_ungated / best_env;
    j["gated_share"] = static_cast<double>(gated_steps) / static_cast<double>(substeps);
    j["gated_equals_ungated"] = same;
    j["overhead"] = 1.0 - best_raw / best_env;
    j["live_update_ns"] = live_s * 1e9;
    j["live_share_of_100_env_steps"] = live_share;
    std::printf("%s: %d env steps (%d physics steps each) in %.3f s: %.0f env steps/s; raw mj_step "
                "%.0f steps/s; overhead %.3f\n",
                task.c_str(), steps, fs, best_env, steps / best_env, physics / best_raw,
                1.0 - best_raw / best_env);
    std::printf("contact gate: %.2fx the env steps/s without it (%.0f); %.0f%% of the physics steps "
                "skipped collision detection; the same states with and without: %s\n",
                best_ungated / best_env, steps / best_ungated, 100.0 * gated_steps / substeps, same ? "yes" : "NO");
    std::printf("live.bin: %.0f ns per counter update, %.2g of the 100 env steps between two updates\n",
                live_s * 1e9, live_share);
    std::printf("%s\n", j.dump().c_str());
    if (!same) throw std::runtime_error("the contact gate changed the states: env.h's promise is broken");
    return 0;
  });
}
