"""One still image from rendered frames (`build/evaluate --render DIR`): frames side by side, or
with --trail one frame holding the darkest pixel of them all, which draws the (dark) robot's
path over the scene.

    critiq-still DIR/episode_001/frame_0007.png DIR/episode_001/frame_0013.png --out push.png
    critiq-still DIR/episode_005/frame_*.png --trail --out nav.png
"""
import argparse
import sys

import numpy as np


def compose(frames, trail):
    if trail:
        return np.min(np.stack(frames), axis=0)
    gap = np.ones((frames[0].shape[0], 8, frames[0].shape[2]), dtype=frames[0].dtype)
    parts = []
    for i, f in enumerate(frames):
        if i:
            parts.append(gap)
        parts.append(f)
    return np.concatenate(parts, axis=1)


def main(argv=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.image as mpimg

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("frames", nargs="+", help="PNG frames, in order")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--trail", action="store_true", help="darkest pixel over all frames")
    args = p.parse_args(argv)
    frames = []
    for path in args.frames:
        try:
            frames.append(mpimg.imread(path)[..., :3])
        except (OSError, ValueError) as e:
            p.error(f"cannot read frame '{path}': {e}")
    if any(f.shape != frames[0].shape for f in frames):
        p.error("frames differ in size")
    mpimg.imsave(args.out, compose(frames, args.trail))
    print(f"wrote {args.out} from {len(frames)} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
