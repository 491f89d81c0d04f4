"""The video of a run: the overview camera filmed during execution, the step written on it.

:class:`VideoRecorder` is driven by the simulated clock of an execution
(:class:`~rpo_framework.recording.ExecutionRecorder` advances it after every physics
step): every ``speed / fps`` seconds of simulated time it asks the backend for a frame
(:meth:`~rpo_framework.interfaces.Backend.video_frame`, the fixed overview camera of
``render``), writes a banner with the step, the skill's phase and the simulated time on
it, and hands it to the encoder. When neither the robot nor the object has moved since the
last frame, that frame's picture is used again (only the banner is new).

Encoders: MP4 (MPEG-4 part 2, ``mp4v``) through OpenCV's ``VideoWriter`` where the
``cv2`` module is installed (it comes with SAPIEN, ``pip install 'rpo[sapien]'``), else an
animated GIF through Pillow (a dependency of rpo). The file is written to a temporary
folder while the robot moves; :func:`rpo_framework.report.write_outputs` moves it into the
run's folder as ``execution.mp4`` / ``execution.gif``.
"""

from __future__ import annotations

import shutil
import tempfile
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import RpoError

#: A frame whose robot joints (rad) and object pose (m, rotation matrix entries) are all
#: within this of the last drawn frame's reuses its picture: at the overview camera's
#: scale (about 5 mm a pixel at 288 x 216) the change is a fraction of a pixel.
STILL = 1e-3
#: Height (pixels) of the banner on top of each frame.
BANNER_H = 16
_BANNER_BG = (28, 30, 36)
_TEXT = (255, 255, 255)
_CLOCK = (255, 236, 170)


def mp4_available() -> bool:
    """Whether OpenCV (``cv2``) is importable and can write MP4 here."""
    try:
        import cv2  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass
class VideoInfo:
    """What the recorder made: the file (``None`` when there is no video, ``reason`` says
    why), its format and size, and what it cost (seconds of wall time)."""

    path: Path | None = None
    format: str = ""
    frames: int = 0
    width: int = 0
    height: int = 0
    fps: float = 0.0
    speed: float = 1.0
    duration_s: float = 0.0  # simulated time filmed
    render_s: float = 0.0  # the backend's pictures
    banner_s: float = 0.0  # writing the step on them
    encode_s: float = 0.0  # the encoder, closing included
    reason: str = ""
    notes: list[str] = field(default_factory=list)
    rendered: int = 0  # frames the backend drew (the others reuse a still scene's picture)
    #: removes the temporary folder of ``path`` (called once the file is moved, or at exit)
    cleanup: Any = field(default=None, repr=False, compare=False)

    @property
    def total_s(self) -> float:
        return self.render_s + self.banner_s + self.encode_s

    def as_dict(self) -> dict[str, Any]:
        return {"file": self.path.name if self.path else None,
                "format": self.format or None, "frames": self.frames, "width": self.width, "height": self.height,
                "fps": self.fps, "speed": self.speed, "filmed_s": round(self.duration_s, 3),
                "render_s": round(self.render_s, 3), "banner_s": round(self.banner_s, 3),
                "encode_s": round(self.encode_s, 3), "total_s": round(self.total_s, 3), "rendered": self.rendered,
                "reason": self.reason, "notes": self.notes}


class _Mp4:
    suffix = ".mp4"

    def __init__(self, path: Path, width: int, height: int, fps: float):
        import cv2

        self._cv2 = cv2
        self.path = path
        self._w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width, height))
        if not self._w.isOpened():
            raise OSError("OpenCV cannot open an MP4 writer here")

    def add(self, rgb: np.ndarray) -> None:
        self._w.write(np.ascontiguousarray(rgb[:, :, ::-1]))  # OpenCV wants BGR

    def close(self) -> None:
        self._w.release()


class _Gif:
    """Pillow's animated GIF: frames are mapped onto the palette of the first one (adaptive,
    255 colours; no dithering), so each costs about 0.5 ms; written on ``close``."""

    suffix = ".gif"

    def __init__(self, path: Path, width: int, height: int, fps: float):
        self.path = path
        self._frames: list[Any] = []
        self._palette = None
        self._ms = max(20, int(round(1000.0 / fps / 10.0)) * 10)  # GIF delays are in 10 ms units

    def add(self, rgb: np.ndarray) -> None:
        from PIL import Image

        img = Image.fromarray(rgb)
        if self._palette is None:
            self._palette = img.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
        self._frames.append(img.quantize(palette=self._palette, dither=Image.Dither.NONE))

    def close(self) -> None:
        if self._frames:
            self._frames[0].save(self.path, save_all=True, append_images=self._frames[1:], duration=self._ms,
                                 loop=0, optimize=False)
        self._frames = []


def check_format(fmt: str) -> None:
    """Refuse ``format: mp4`` where OpenCV is missing (before a run plans and executes)."""
    if fmt == "mp4" and not mp4_available():
        raise RpoError("execution.video.format mp4 needs OpenCV (the cv2 module, installed with "
                       "pip install 'rpo[sapien]'); use format auto or gif")


def _open_encoder(fmt: str, folder: Path, width: int, height: int, fps: float) -> tuple[Any, list[str]]:
    """The encoder for ``fmt`` (auto | mp4 | gif) and notes about the choice."""
    notes = []
    if fmt in ("auto", "mp4"):
        if mp4_available():
            try:
                return _Mp4(folder / "execution.mp4", width, height, fps), notes
            except OSError as exc:
                if fmt == "mp4":
                    raise RpoError(f"execution.video.format mp4: {exc}") from None
                notes.append(f"{exc}: GIF instead")
        elif fmt == "mp4":
            check_format(fmt)
        else:
            notes.append("no OpenCV (cv2) installed: GIF instead of MP4")
    return _Gif(folder / "execution.gif", width, height, fps), notes


class VideoRecorder:
    """Films a backend on the simulated clock (see the module notes).

    ``settings`` is a :class:`~rpo_framework.task_settings.VideoSettings`. Call :meth:`advance` with
    the simulated time whenever it moves on, :meth:`set_label` when the step or phase
    changes, and :meth:`finish` at the end (it takes the last frame and closes the file).
    """

    def __init__(self, backend: Any, settings: Any):
        check_format(settings.format)
        self.backend = backend
        self.width, self.height = int(settings.width), int(settings.height)
        self.fps, self.speed = float(settings.fps), float(settings.speed)
        self.format = settings.format
        self.period = self.speed / self.fps  # simulated seconds between frames
        self.label = ""
        self.info = VideoInfo(width=self.width, height=self.height, fps=self.fps, speed=self.speed)
        self._next_t = 0.0
        self._clock = 0.0
        self._enc: Any = None
        self._dir: Path | None = None
        self._last_state: np.ndarray | None = None
        self._last_picture: np.ndarray | None = None
        self._banners: dict[str, Any] = {}
        self._font: Any = None
        self.off = False  # the backend cannot film: nothing more is asked of it

    # ------------------------------------------------------------------ driving

    def set_label(self, text: str) -> None:
        self.label = text

    def advance(self, clock: float) -> None:
        """The simulated clock is now ``clock``: take the frames that are due."""
        self._clock = clock
        if self.off or clock < self._next_t:
            return
        due = int((clock - self._next_t) // self.period) + 1
        self._next_t += due * self.period
        self._frame(repeat=due)

    def finish(self) -> VideoInfo:
        """The last frame, the file closed; what was made."""
        if not self.off:
            self._frame(repeat=1, force=True)
        if self._enc is not None:
            t0 = time.perf_counter()
            try:
                self._enc.close()
                self.info.path = self._enc.path
                self.info.format = self._enc.suffix[1:]
            except OSError as exc:
                self.info.reason = f"the video could not be written: {exc}"
            self.info.encode_s += time.perf_counter() - t0
            self._enc = None
        self.info.duration_s = self._clock
        return self.info

    # ------------------------------------------------------------------ frames

    def _state(self) -> np.ndarray | None:
        b = self.backend
        try:
            return np.concatenate([np.asarray(b.robot_configuration(), float).ravel(),
                                   np.asarray(b.object_pose(), float).ravel()])
        except Exception:  # a backend without these: every frame is rendered
            return None

    def _picture(self) -> np.ndarray | None:
        state = self._state()
        if (state is not None and self._last_state is not None and self._last_picture is not None
                and np.max(np.abs(state - self._last_state)) < STILL):
            return self._last_picture
        t0 = time.perf_counter()
        img = self.backend.video_frame(self.width, self.height)
        self.info.render_s += time.perf_counter() - t0
        if img is None:
            return None
        self.info.rendered += 1
        img = np.asarray(img, np.uint8)
        if img.shape != (self.height, self.width, 3):
            img = img[..., :3]
            if img.shape[:2] != (self.height, self.width):
                raise RpoError(f"the {getattr(self.backend, 'name', '?')} backend gave a video frame of shape "
                               f"{img.shape}, not ({self.height}, {self.width}, 3)")
        self._last_state, self._last_picture = state, img
        return img

    def _frame(self, repeat: int, force: bool = False) -> None:
        picture = self._picture()
        if picture is None:
            self.off = True
            why = getattr(self.backend, "no_video_reason", "") or "it gives no video frames"
            self.info.reason = f"no video: the {getattr(self.backend, 'name', 'unknown')} backend cannot film ({why})"
            return
        t0 = time.perf_counter()
        frame = picture.copy()
        frame[:BANNER_H] = self._banner(self.label, self._clock)
        t1 = time.perf_counter()
        self.info.banner_s += t1 - t0
        try:
            if self._enc is None:
                self._dir = Path(tempfile.mkdtemp(prefix="rpo_video_"))
                # the folder lives as long as the info (the report) unless the file is moved first
                self.info.cleanup = weakref.finalize(self.info, shutil.rmtree, str(self._dir), True)
                self._enc, notes = _open_encoder(self.format, self._dir, self.width, self.height, self.fps)
                self.info.notes += notes
            for _ in range(repeat):
                self._enc.add(frame)
        except OSError as exc:  # a full disk, say: the video stops, the run goes on
            self.off = True
            self.info.reason = f"the video stopped at {self._clock:.1f} s: {exc}"
            return
        finally:
            self.info.encode_s += time.perf_counter() - t1
        self.info.frames += repeat

    def _banner(self, label: str, clock: float) -> np.ndarray:
        """``BANNER_H`` rows: the label on the left, the simulated time (and the speed-up)
        on the right; the label's part is drawn once per label."""
        from PIL import Image, ImageDraw, ImageFont

        if self._font is None:
            self._font = ImageFont.load_default()
        base = self._banners.get(label)
        if base is None:
            base = Image.new("RGB", (self.width, BANNER_H), _BANNER_BG)
            ImageDraw.Draw(base).text((4, 2), label, fill=_TEXT, font=self._font)
            if len(self._banners) > 64:
                self._banners.clear()
            self._banners[label] = base
        img = base.copy()
        clock_text = f"t {clock:5.1f} s" + (f"  x{self.speed:g}" if self.speed != 1 else "")
        d = ImageDraw.Draw(img)
        w = d.textlength(clock_text, font=self._font)
        d.rectangle([self.width - w - 8, 0, self.width, BANNER_H], fill=_BANNER_BG)
        d.text((self.width - w - 4, 2), clock_text, fill=_CLOCK, font=self._font)
        return np.asarray(img)
