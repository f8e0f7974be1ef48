// Episode frames to PNG files, and ffmpeg (run as a child process) to turn them into MP4s.
#include "recorder.h"

#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <vector>

extern char** environ;

namespace critiq {
namespace fs = std::filesystem;

namespace {
double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}
}  // namespace

EpisodeRecorder::EpisodeRecorder(const MujocoEnv& env, const RecordOptions& options)
    : env_(env),
      opt_(options),
      renderer_(env.model(), options.width, options.height, options.camera) {
  if (opt_.dir.empty()) throw std::runtime_error("--render needs a directory");
  if (opt_.episodes < 1) throw std::runtime_error("render episodes must be >= 1");
  if (opt_.every < 1) throw std::runtime_error("render every must be >= 1");
  for (int ep = 0; ep < opt_.episodes; ++ep) {
    for (const std::string& p : {EpisodeDir(ep), EpisodeDir(ep) + ".mp4"}) {
      if (fs::exists(p) && !opt_.overwrite) {
        throw std::runtime_error("'" + p + "' exists (use --overwrite to replace it)");
      }
    }
  }
  std::error_code ec;
  fs::create_directories(opt_.dir, ec);
  if (ec || !fs::is_directory(opt_.dir)) {
    throw std::runtime_error("cannot create render directory '" + opt_.dir + "'");
  }
  if (opt_.mp4) ffmpeg_ = FindOnPath("ffmpeg");
}

std::string EpisodeRecorder::EpisodeDir(int episode) const {
  char name[32];
  std::snprintf(name, sizeof(name), "/episode_%03d", episode);
  return opt_.dir + name;
}

void EpisodeRecorder::OnReset(int episode) {
  if (episode >= opt_.episodes) return;
  const std::string dir = EpisodeDir(episode);
  // A previous run's frames would otherwise end up in this episode's video.
  fs::remove_all(dir);
  fs::remove(dir + ".mp4");
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw std::runtime_error("cannot create '" + dir + "': " + ec.message());
  episode_frames_ = 0;
  Frame(episode);
}

void EpisodeRecorder::OnStep(int episode) {
  if (episode >= opt_.episodes) return;
  if (env_.steps() % opt_.every == 0 || env_.done()) Frame(episode);
  if (env_.done() && encodes_mp4()) {
    EncodeMp4(ffmpeg_, EpisodeDir(episode), 1.0 / (env_.dt() * opt_.every),
              EpisodeDir(episode) + ".mp4");
  }
}

void EpisodeRecorder::Frame(int episode) {
  auto t0 = std::chrono::steady_clock::now();
  const RgbImage& image = renderer_.Render(env_.data());
  render_s_ += Seconds(t0);
  char name[32];
  std::snprintf(name, sizeof(name), "/frame_%04d.png", episode_frames_);
  t0 = std::chrono::steady_clock::now();
  WritePng(EpisodeDir(episode) + name, image);
  write_s_ += Seconds(t0);
  ++episode_frames_;
  ++frames_;
}

std::string FindOnPath(const std::string& program) {
  const char* path = std::getenv("PATH");
  if (!path) return "";
  std::string dirs = path;
  size_t start = 0;
  while (start <= dirs.size()) {
    size_t end = dirs.find(':', start);
    if (end == std::string::npos) end = dirs.size();
    const std::string dir = end > start ? dirs.substr(start, end - start) : ".";
    const std::string candidate = dir + "/" + program;
    struct stat st;
    if (stat(candidate.c_str(), &st) == 0 && S_ISREG(st.st_mode) &&
        access(candidate.c_str(), X_OK) == 0) {
      return candidate;
    }
    start = end + 1;
  }
  return "";
}

void EncodeMp4(const std::string& ffmpeg, const std::string& frames_dir, double fps,
               const std::string& out) {
  char rate[32];
  std::snprintf(rate, sizeof(rate), "%.6g", fps);
  // H.264 in yuv420p needs even sides: pad by one pixel where a side is odd.
  std::vector<std::string> args = {ffmpeg, "-nostdin", "-y", "-loglevel", "error",
                                   "-framerate", rate, "-i", frames_dir + "/frame_%04d.png",
                                   "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264",
                                   "-pix_fmt", "yuv420p", out};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid;
  const int err = posix_spawn(&pid, ffmpeg.c_str(), nullptr, nullptr, argv.data(), environ);
  if (err != 0) throw std::runtime_error("cannot run '" + ffmpeg + "': " + std::strerror(err));
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) throw std::runtime_error("waiting for ffmpeg failed");
  }
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    throw std::runtime_error("ffmpeg failed (status " +
                             std::to_string(WIFEXITED(status) ? WEXITSTATUS(status) : -1) +
                             ") writing '" + out + "'");
  }
}

}  // namespace critiq
