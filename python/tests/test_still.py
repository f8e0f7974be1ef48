"""still.py: frames side by side, or the darkest pixel of all (the robot's trail)."""
import numpy as np

from critiq_retry import still


def test_side_by_side_and_trail():
    a = np.full((4, 5, 3), 0.9, dtype=np.float32)
    b = a.copy()
    a[1, 1] = 0.1
    b[2, 3] = 0.2
    side = still.compose([a, b], trail=False)
    assert side.shape == (4, 5 + 8 + 5, 3)
    assert side[1, 1, 0] == np.float32(0.1) and side[2, 13 + 3, 0] == np.float32(0.2)
    trail = still.compose([a, b], trail=True)
    assert trail.shape == a.shape
    assert trail[1, 1, 0] == np.float32(0.1) and trail[2, 3, 0] == np.float32(0.2)
    assert trail[0, 0, 0] == np.float32(0.9)


def test_writes_a_png(tmp_path):
    import matplotlib.image as mpimg
    frame = tmp_path / "f.png"
    mpimg.imsave(frame, np.zeros((6, 7, 3)))
    out = tmp_path / "out.png"
    assert still.main([str(frame), str(frame), "--out", str(out)]) == 0
    assert mpimg.imread(out).shape[:2] == (6, 7 + 8 + 7)
