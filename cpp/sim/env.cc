// Episode bookkeeping for every task, and the MuJoCo stepping the Stretch tasks share.
#include "env.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace critiq {

int CheckOptions(const char* task, int requested, int default_n, int min_n, int max_n) {
  const int n = requested == 0 ? default_n : requested;
  if (n < min_n || n > max_n) {
    throw std::runtime_error(std::string(task) + ": number of options must be in " +
                             std::to_string(min_n) + ".." + std::to_string(max_n) + ", got " +
                             std::to_string(requested));
  }
  return n;
}

Env::Env(int num_options, int horizon)
    : num_options_(num_options), horizon_(horizon), tried_(num_options, 0) {}

void Env::Reset(uint64_t seed) {
  Rng rng(seed);
  const int context = num_options_ > 0 ? rng.UniformInt(num_options_) : 0;
  ResetWithContext(seed, context);
}

void Env::ResetWithContext(uint64_t seed, int context) {
  if (context < 0 || (num_options_ > 0 && context >= num_options_)) {
    throw std::out_of_range("context out of range");
  }
  // The state noise stream is separate from the context draw, so a given seed gives the same
  // start state whichever context is forced.
  Rng rng = Rng::Stream(seed, 1);
  context_ = context;
  std::fill(tried_.begin(), tried_.end(), 0);
  steps_ = 0;
  done_ = false;
  ResetSim(rng);
  UpdateTried();
}

StepResult Env::Step(const float* action) {
  if (done_) throw std::logic_error(std::string(name()) + ": Step() after the episode ended");
  const int na = action_dim();
  clipped_.resize(na);
  for (int i = 0; i < na; ++i) {
    const float a = action[i];
    clipped_[i] = std::isfinite(a) ? std::clamp(a, -1.0f, 1.0f) : 0.0f;
  }
  ApplyAction(clipped_.data());
  StepResult r;
  r.diverged = !Simulate(&r.collision);
  ++steps_;
  if (r.diverged) {
    r.failure = true;
  } else {
    UpdateTried();
    r.success = SucceededFor(context_);
    r.failure = !r.success && Failed();
  }
  r.truncated = !r.terminal() && steps_ >= horizon_;
  r.reward = Reward(r);
  done_ = r.done();
  return r;
}

void Env::Observe(View view, Eigen::VectorXf* x) const {
  const int f = feature_dim();
  const int flags = view == View::kTeacher || student_flags_ ? num_options_ : 0;
  x->resize(f + flags);
  Features(x->data());
  for (int i = 0; i < flags; ++i) {
    const bool on = view == View::kTeacher ? i == context_ : tried_[i] != 0;
    (*x)[f + i] = on ? 1.0f : 0.0f;
  }
}

int Env::num_tried() const {
  return static_cast<int>(std::count(tried_.begin(), tried_.end(), 1));
}

void Env::Save(EnvSnapshot* snap) const {
  SaveSim(&snap->sim);
  snap->tried = tried_;
  snap->context = context_;
  snap->steps = steps_;
  snap->done = done_;
}

void Env::Restore(const EnvSnapshot& snap) {
  if (snap.tried.size() != tried_.size() || !RestoreSim(snap.sim)) {
    throw std::invalid_argument(std::string(name()) + ": snapshot does not match this task");
  }
  tried_ = snap.tried;
  context_ = snap.context;
  steps_ = snap.steps;
  done_ = snap.done;
}

MujocoEnv::MujocoEnv(UniqueMjModel model, int num_options, int frame_skip, int horizon)
    : Env(num_options, horizon),
      model_(std::move(model)),
      data_(mj_makeData(model_.get())),
      frame_skip_(frame_skip) {
  if (!data_) throw std::runtime_error("mj_makeData failed");
  const mjModel* m = model_.get();
  // mj_kinematics, which the gate runs before each physics step, normalises free and ball
  // joints' quaternions in qpos in place (MuJoCo 2.2), which would change the numbers: models
  // with them (nq > nv) or with mocap bodies are never gated.
  gate_never_ = m->npair > 0 || m->opt.collision == mjCOL_PAIR || m->nq != m->nv || m->nmocap > 0;
  for (int g1 = 0; g1 < m->ngeom; ++g1) {
    for (int g2 = g1 + 1; g2 < m->ngeom; ++g2) {
      if (m->body_weldid[m->geom_bodyid[g1]] == m->body_weldid[m->geom_bodyid[g2]]) continue;
      if (!(m->geom_contype[g1] & m->geom_conaffinity[g2]) && !(m->geom_contype[g2] & m->geom_conaffinity[g1])) continue;
      gate_pairs_.emplace_back(g1, g2);
      if (m->geom_rbound[g1] <= 0 && m->geom_rbound[g2] <= 0) gate_never_ = true;
    }
  }
  set_contact_gate(true);
}

bool MujocoEnv::MayTouch() const {
  constexpr mjtNum kSlack = 1e-3;  // metres, beyond the margins: rounding never decides a skip
  const mjModel* m = model_.get();
  const mjData* d = data_.get();
  const mjtNum o_margin = (m->opt.enableflags & mjENBL_OVERRIDE) ? std::abs(m->opt.o_margin) : 0.0;
  // How far geom g's centre lies outside geom b: above a plane's surface, outside a box (0
  // inside); -1 for other types (no bound beyond the spheres).
  auto outside = [&](int b, int g) -> mjtNum {
    const mjtNum* mat = d->geom_xmat + 9 * b;
    mjtNum dif[3];
    mju_sub3(dif, d->geom_xpos + 3 * g, d->geom_xpos + 3 * b);
    if (m->geom_type[b] == mjGEOM_PLANE) return dif[0] * mat[2] + dif[1] * mat[5] + dif[2] * mat[8];
    if (m->geom_type[b] != mjGEOM_BOX) return -1.0;
    mjtNum sq = 0.0;
    for (int j = 0; j < 3; ++j) {  // the box frame's axis j is column j of geom_xmat
      const mjtNum local = dif[0] * mat[j] + dif[1] * mat[3 + j] + dif[2] * mat[6 + j];
      const mjtNum out = std::abs(local) - m->geom_size[3 * b + j];
      if (out > 0) sq += out * out;
    }
    return std::sqrt(sq);
  };
  for (const auto& [g1, g2] : gate_pairs_) {
    const mjtNum r1 = m->geom_rbound[g1], r2 = m->geom_rbound[g2];
    const mjtNum reach = m->geom_margin[g1] + m->geom_margin[g2] + o_margin + kSlack;
    // Each test is a lower bound on the gap between the two geoms' surfaces; one above the
    // reach is enough to rule the pair out.
    if (r1 > 0 && r2 > 0 && mju_dist3(d->geom_xpos + 3 * g1, d->geom_xpos + 3 * g2) > r1 + r2 + reach) continue;
    if (r2 > 0 && outside(g1, g2) > r2 + reach) continue;
    if (r1 > 0 && outside(g2, g1) > r1 + reach) continue;
    return true;
  }
  return false;
}

void MujocoEnv::ResetSim(Rng& rng) {
  mj_resetData(model_.get(), data_.get());
  ResetState(rng);
  Kinematics();
  gate_wait_ = gate_backoff_ = 0;
}

void MujocoEnv::Kinematics() {
  const int nq = model_->nq;
  raw_qpos_.resize(nq);
  std::memcpy(raw_qpos_.data(), data_->qpos, sizeof(mjtNum) * nq);
  mj_kinematics(model_.get(), data_.get());
}

bool MujocoEnv::CheckDiverged() const {
  const mjData* d = data_.get();
  for (int w : {mjWARN_BADQPOS, mjWARN_BADQVEL, mjWARN_BADQACC, mjWARN_CONTACTFULL,
                mjWARN_CNSTRFULL}) {
    if (d->warning[w].number > 0) return true;
  }
  for (int i = 0; i < model_->nq; ++i) {
    if (!std::isfinite(d->qpos[i])) return true;
  }
  for (int i = 0; i < model_->nv; ++i) {
    if (!std::isfinite(d->qvel[i])) return true;
  }
  return false;
}

bool MujocoEnv::Simulate(bool* collision) {
  mjModel* m = model_.get();
  mjData* d = data_.get();
  *collision = false;
  bool ok = true;
  const int flags = m->opt.disableflags;
  const bool gate = contact_gate_ && !(flags & (mjDSBL_CONTACT | mjDSBL_CONSTRAINT));
  for (int k = 0; k < frame_skip_; ++k) {
    BeforeSubstep();
    ++substeps_;
    if (gate && gate_wait_ > 0) {
      --gate_wait_;
    } else if (gate) {
      // The geoms where this step's collision detection will see them (mj_step leaves them at
      // the state before its integration; a task may have moved a joint since).
      mj_kinematics(m, d);
      if (MayTouch()) {
        // Geoms in reach tend to stay there (a block on its table): test again only after
        // 1, 2, 4, ... 64 steps, so such a task pays little for the test.
        gate_wait_ = gate_backoff_;
        gate_backoff_ = std::min(2 * gate_backoff_ + 1, 63);
      } else {
        gate_backoff_ = 0;
        m->opt.disableflags = flags | mjDSBL_CONTACT;
        ++gated_substeps_;
      }
    }
    mj_step(m, d);
    m->opt.disableflags = flags;
    // MuJoCo resets the data itself on bad qacc; the warning counter is how we find out.
    if (CheckDiverged()) {
      ok = false;
      break;
    }
    *collision = *collision || SubstepCollision();
  }
  // Positions for the observations (mj_step leaves xpos at the pre-step state). mj_kinematics
  // does not touch qacc_warmstart, so restored snapshots replay bit for bit.
  Kinematics();
  return ok;
}

// Layout: qpos (nq), qvel (nv), act (na), ctrl (nu), qacc_warmstart (nv), time (1).
void MujocoEnv::SaveSim(std::vector<double>* out) const {
  const mjModel* m = model_.get();
  const mjData* d = data_.get();
  out->resize(m->nq + 2 * m->nv + m->na + m->nu + 1);
  double* p = out->data();
  auto put = [&p](const mjtNum* src, int len) {
    std::memcpy(p, src, sizeof(mjtNum) * len);
    p += len;
  };
  put(raw_qpos_.size() == static_cast<size_t>(m->nq) ? raw_qpos_.data() : d->qpos, m->nq);
  put(d->qvel, m->nv);
  put(d->act, m->na);
  put(d->ctrl, m->nu);
  put(d->qacc_warmstart, m->nv);
  *p = d->time;
}

bool MujocoEnv::LoadSimState(const mjModel* m, const std::vector<double>& in, mjData* d) {
  if (in.size() != static_cast<size_t>(m->nq + 2 * m->nv + m->na + m->nu + 1)) return false;
  const double* p = in.data();
  auto get = [&p](mjtNum* dst, int len) {
    std::memcpy(dst, p, sizeof(mjtNum) * len);
    p += len;
  };
  get(d->qpos, m->nq);
  get(d->qvel, m->nv);
  get(d->act, m->na);
  get(d->ctrl, m->nu);
  get(d->qacc_warmstart, m->nv);
  d->time = *p;
  for (auto& w : d->warning) w.number = 0;
  return true;
}

bool MujocoEnv::RestoreSim(const std::vector<double>& in) {
  if (!LoadSimState(model_.get(), in, data_.get())) return false;
  Kinematics();
  gate_wait_ = gate_backoff_ = 0;
  return true;
}

void MujocoEnv::ZeroVelocities() {
  mju_zero(data_->qvel, model_->nv);
  mju_zero(data_->qacc_warmstart, model_->nv);
}

}  // namespace critiq
