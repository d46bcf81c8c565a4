"""Video IO (strasnet.data.video): written files decode to the frames given, at their exact size,
appear only when whole, and unreadable files are one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from strasnet.data.video import VideoError, VideoWriter, check_video, read_video, video_info
from strasnet.errors import UserError


def frames_like_video(n: int, h: int, w: int) -> np.ndarray:
    """(n, H, W, 3) uint8: smooth colour ramps that move by 3 px per frame (codec-friendly)."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    out = []
    for i in range(n):
        r = 128 + 100 * np.sin((xx + 3 * i) / 40.0)
        g = 128 + 100 * np.cos(yy / 30.0)
        b = np.full_like(xx, 40.0 + 20 * i)
        out.append(np.stack([r, g, b], -1))
    return np.clip(np.round(np.stack(out)), 0, 255).astype(np.uint8)


def test_h264_keeps_the_exact_570_by_760_size_and_frame_count(tmp_path):
    frames = frames_like_video(6, 570, 760)
    path = tmp_path / "clip.mp4"
    with VideoWriter(path, fps=25, size=(570, 760)) as video:
        for f in frames:
            video.write(f)
    assert video.codec == "libx264" and video.pix_fmt == "yuv420p" and video.frames == 6
    assert video_info(path) == (6, 25.0, (570, 760))
    check_video(path, 6, (570, 760))
    decoded = list(read_video(path))
    assert [i for i, _, _ in decoded] == list(range(6))
    assert np.allclose([t for _, t, _ in decoded], np.arange(6) / 25.0)
    for (_, _, rgb), original in zip(decoded, frames):
        assert rgb.shape == (570, 760, 3) and rgb.dtype == np.uint8
        # crf 18 on smooth content: a few grey levels off on average (4:2:0 halves the colour)
        assert np.abs(rgb.astype(int) - original).mean() < 3.0
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]  # no temporary left


def test_odd_sizes_stay_exact_as_h264_444(tmp_path):
    path = tmp_path / "odd.mp4"
    with VideoWriter(path, fps=10, size=(49, 63)) as video:
        for f in frames_like_video(3, 49, 63):
            video.write(f)
    assert video.pix_fmt == "yuv444p"
    check_video(path, 3, (49, 63))


def test_the_opencv_fallback_writes_mp4v_that_decodes(tmp_path):
    path = tmp_path / "cv.mp4"
    frames = frames_like_video(4, 48, 64)
    with VideoWriter(path, fps=25, size=(48, 64), backend="opencv") as video:
        for f in frames:
            video.write(f)
    assert video.codec == "mp4v"
    check_video(path, 4, (48, 64))
    with pytest.raises(VideoError, match="odd side"):
        VideoWriter(tmp_path / "odd.mp4", fps=25, size=(49, 64), backend="opencv")


def test_an_error_while_writing_leaves_no_file(tmp_path):
    path = tmp_path / "broken.mp4"
    with pytest.raises(RuntimeError, match="stop"):
        with VideoWriter(path, fps=25, size=(48, 64)) as video:
            video.write(frames_like_video(1, 48, 64)[0])
            raise RuntimeError("stop")
    with pytest.raises(ValueError, match="must be uint8"):
        with VideoWriter(path, fps=25, size=(48, 64)) as video:
            video.write(np.zeros((48, 60, 3), np.uint8))
    with pytest.raises(VideoError, match="no frame was written"):
        with VideoWriter(path, fps=25, size=(48, 64)):
            pass
    assert list(tmp_path.iterdir()) == []


def test_unreadable_or_wrong_videos_are_one_line_user_errors(tmp_path):
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video" * 10)
    for path, what in [(junk, "not a readable video"), (tmp_path / "missing.mp4", "no such video")]:
        for call in (lambda p: list(read_video(p)), video_info):
            with pytest.raises(UserError, match=what) as err:
                call(path)
            assert str(path) in str(err.value) and "\n" not in str(err.value)
    good = tmp_path / "good.mp4"
    with VideoWriter(good, fps=25, size=(48, 64)) as video:
        for f in frames_like_video(2, 48, 64):
            video.write(f)
    with pytest.raises(VideoError, match="decodes to 2 frames, expected 3"):
        check_video(good, 3, (48, 64))
    with pytest.raises(VideoError, match="expected 50x64"):
        check_video(good, 2, (50, 64))
    with pytest.raises(VideoError, match="suffix"):
        VideoWriter(tmp_path / "x.gif", fps=25, size=(48, 64))


def test_a_video_without_frames_is_a_user_error(tmp_path):
    import av

    empty = tmp_path / "empty.mp4"
    with av.open(str(empty), "w") as container:
        stream = container.add_stream("libx264", rate=25)
        stream.width, stream.height, stream.pix_fmt = 64, 48, "yuv420p"
        container.start_encoding()  # the header alone: no frame
    zero = tmp_path / "zero.mp4"
    zero.write_bytes(b"")
    with pytest.raises(UserError, match="not a readable video"):
        video_info(zero)
    for call in (lambda p: list(read_video(p)), video_info):
        with pytest.raises(UserError, match="holds no (frame|video stream)"):
            call(empty)
