// Frames and videos of evaluation episodes: PNGs of the first episodes from a task's camera
// (DIR/episode_000/frame_0000.png ...), and DIR/episode_000.mp4 when ffmpeg is on PATH.
#pragma once

#include <memory>
#include <string>

#include "env.h"
#include "renderer.h"

namespace critiq {

struct RecordOptions {
  std::string dir;             // output directory (created)
  int episodes = 1;            // record the first K episodes
  int every = 1;               // a frame every N env steps; the reset and final states always
  int width = 640;             // frame size (pixels)
  int height = 480;
  std::string camera = "view";  // the MJCF camera to render from
  bool mp4 = true;             // encode an MP4 per episode when ffmpeg is on PATH
  bool overwrite = false;      // replace the episode folders and videos a previous run wrote
};

class EpisodeRecorder {
 public:
  // Throws on bad options, a missing camera, an OSMesa failure, or (without overwrite) an episode
  // folder or video already in `dir`.
  EpisodeRecorder(const MujocoEnv& env, const RecordOptions& options);

  // Call after env.Reset() and after every env.Step(); episodes from K on are ignored. The last
  // step of a recorded episode also encodes its MP4 (throws if ffmpeg fails).
  void OnReset(int episode);
  void OnStep(int episode);

  bool encodes_mp4() const { return !ffmpeg_.empty(); }  // false: ffmpeg is not on PATH
  int frames() const { return frames_; }
  double mean_render_ms() const { return frames_ ? render_s_ * 1e3 / frames_ : 0.0; }
  double mean_write_ms() const { return frames_ ? write_s_ * 1e3 / frames_ : 0.0; }

 private:
  void Frame(int episode);
  std::string EpisodeDir(int episode) const;

  const MujocoEnv& env_;
  RecordOptions opt_;
  Renderer renderer_;
  std::string ffmpeg_;
  int episode_frames_ = 0;  // frames written in the current episode
  int frames_ = 0;
  double render_s_ = 0.0, write_s_ = 0.0;
};

// The full path of an executable `program` found in $PATH, or "" when there is none.
std::string FindOnPath(const std::string& program);

// Runs `ffmpeg` on frames_dir/frame_%04d.png at `fps` into `out` (H.264, yuv420p). Throws with the
// exit status when ffmpeg fails.
void EncodeMp4(const std::string& ffmpeg, const std::string& frames_dir, double fps,
               const std::string& out);

}  // namespace critiq
