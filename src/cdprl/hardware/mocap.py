"""Motion capture: an emulated 100 Hz Vicon on its own clock, and a live Vicon DataStream SDK source.

:class:`MocapRecorder` samples the plant's pose (fed each PLC cycle through :meth:`MocapRecorder.observe`)
at its own frame times: t_mocap = offset_s + (1 + drift_ppm 1e-6) t_plc, frame k at t_mocap = k / rate.
It adds what a real system does to the data: a fixed frame transform (rotation, translation), Gaussian
noise (default 0.1 mm per axis, i.e. about the paper's "< 0.2 mm error" at 2 sigma), occlusions (NaN rows)
and dropped frames (missing rows, frame numbers jump) — all from one seeded generator.

:class:`ViconDssdkSource` uses the ``vicon_dssdk`` client API (``Connect``, ``EnableSegmentData``,
``GetFrame``, ``GetFrameNumber``, ``GetSegmentGlobalTranslation`` -> ((x, y, z) mm, occluded),
``GetLatencyTotal``; usage as in pysio-hermes-vicon ``hermes/vicon/producer.py``). The SDK is not on PyPI
(it ships with Vicon's DataStream SDK), so it is imported lazily and any client with these methods works.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.hardware.interfaces import Clock, MocapFrame, MocapLog, SystemClock


class MocapError(CdprlError):
    """The motion-capture stream failed."""


class MocapRecorder:
    """Emulated Vicon: frames at ``rate_hz`` on its own clock (see the module docstring)."""

    def __init__(
        self,
        rate_hz: float = 100.0,
        offset_s: float = 0.0,
        drift_ppm: float = 0.0,
        noise_std_m: float = 0.1e-3,
        *,
        occlusion_prob: float = 0.0,
        occlusion_frames: tuple[int, int] = (2, 10),
        drop_prob: float = 0.0,
        rotation: np.ndarray | None = None,
        translation_m: np.ndarray | None = None,
        first_frame: int = 1,
        seed: int = 0,
        name: str = "CDPR:Platform",
    ) -> None:
        self.rate_hz, self.offset_s, self.drift = float(rate_hz), float(offset_s), drift_ppm * 1e-6
        self.noise_std_m = noise_std_m
        self.occlusion_prob, self.occlusion_frames, self.drop_prob = (
            occlusion_prob,
            occlusion_frames,
            drop_prob,
        )
        self.rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        self.translation_m = np.zeros(3) if translation_m is None else np.asarray(translation_m, dtype=float)
        self.first_frame, self.name = first_frame, name
        self._rng = np.random.default_rng(seed)
        self._k = 0  # next frame index (0-based, frame number = first_frame + k)
        self._prev: tuple[float, np.ndarray] | None = None
        self._occluded_left = 0
        self._frames: list[int] = []
        self._pos: list[np.ndarray] = []
        self._latest: MocapFrame | None = None

    def mocap_time(self, t_plc_s: float) -> float:
        """The recorder's clock at PLC time ``t_plc_s``."""
        return self.offset_s + (1.0 + self.drift) * t_plc_s

    def plc_time(self, t_mocap_s: float) -> float:
        return (t_mocap_s - self.offset_s) / (1.0 + self.drift)

    def observe(self, t_plc_s: float, pose: np.ndarray) -> None:
        """Feed the true pose (6,) at PLC time ``t_plc_s``; emits every frame due up to that time."""
        p = np.asarray(pose, dtype=float)[:3]
        prev = self._prev or (t_plc_s, p)
        t_now = self.mocap_time(t_plc_s)
        while self._k / self.rate_hz <= t_now:
            tp = self.plc_time(self._k / self.rate_hz)
            if tp <= prev[0] or t_plc_s <= prev[0]:
                q = prev[1]  # before the first observation the platform rests where first seen
            else:
                w = (tp - prev[0]) / (t_plc_s - prev[0])
                q = prev[1] * (1.0 - w) + p * w
            self._emit(q)
        self._prev = (t_plc_s, p)

    def _emit(self, q: np.ndarray) -> None:
        frame = self.first_frame + self._k
        t = self._k / self.rate_hz
        self._k += 1
        rng = self._rng
        noise = rng.normal(0.0, self.noise_std_m, 3)
        drop = rng.random() < self.drop_prob
        if self._occluded_left == 0 and rng.random() < self.occlusion_prob:
            lo, hi = self.occlusion_frames
            self._occluded_left = int(rng.integers(lo, hi + 1))
        if self._occluded_left > 0:
            self._occluded_left -= 1
            pos = np.full(3, np.nan)
        else:
            pos = self.rotation @ q + self.translation_m + noise
        if drop:
            return
        self._frames.append(frame)
        self._pos.append(pos)
        self._latest = MocapFrame(t_s=t, frame=frame, position_m=pos)

    def latest(self) -> MocapFrame | None:
        """The most recent frame (a :class:`~cdprl.hardware.interfaces.MocapSource`)."""
        return self._latest

    def log(self) -> MocapLog:
        """Every recorded frame; t = (frame - first recorded frame) / rate, as read back from a file."""
        frame = np.array(self._frames, dtype=np.int64)
        pos = np.array(self._pos).reshape(-1, 3)
        t = (frame - (frame[0] if frame.size else 0)) / self.rate_hz
        return MocapLog(t_s=t, frame=frame, position_m=pos, rate_hz=self.rate_hz, name=self.name)


def dssdk_client_factory() -> Any:
    """A real ``vicon_dssdk`` client (imported only when called)."""
    try:
        from vicon_dssdk import ViconDataStream  # type: ignore[import-not-found]
    except ImportError:
        raise MocapError(
            "live Vicon needs vicon_dssdk (install it from Vicon's DataStream SDK folder)"
        ) from None
    return ViconDataStream.Client()


class ViconDssdkSource:
    """Live segment position from a Vicon DataStream server (a :class:`MocapSource`).

    ``latest()`` pulls one frame: NaN position when the segment is occluded; dropped frames (frame-number
    jumps) are counted; a repeated frame number returns the previous frame. An SDK exception counts as an
    error and returns ``None``; more than ``max_consecutive_errors`` in a row raise :class:`MocapError`.
    """

    def __init__(
        self,
        client_factory: Callable[[], Any] = dssdk_client_factory,
        host: str = "localhost:801",
        subject: str = "CDPR",
        segment: str = "Platform",
        *,
        clock: Clock | None = None,
        max_consecutive_errors: int = 5,
    ) -> None:
        self.client_factory, self.host, self.subject, self.segment = client_factory, host, subject, segment
        self.clock = clock or SystemClock()
        self.max_consecutive_errors = max_consecutive_errors
        self.client: Any = None
        self.rate_hz = 100.0
        self.n_frames = self.n_dropped = self.n_repeated = self.n_errors = self.n_occluded = 0
        self._consecutive = 0
        self._last: MocapFrame | None = None

    def open(self) -> None:
        """Create the client, connect and enable segment data (fails with :class:`MocapError`)."""
        try:
            client = self.client_factory()
            client.Connect(self.host)
            client.EnableSegmentData()
            if hasattr(client, "SetBufferSize"):
                client.SetBufferSize(1)
            client.GetFrame()
            if hasattr(client, "GetFrameRate"):
                self.rate_hz = float(client.GetFrameRate()) or self.rate_hz
        except MocapError:
            raise
        except Exception as exc:
            raise MocapError(f"Vicon {self.host}: cannot connect: {exc}") from None
        self.client = client

    def close(self) -> None:
        client, self.client = self.client, None
        if client is not None and hasattr(client, "Disconnect"):
            try:
                client.Disconnect()
            except Exception:
                pass

    def __enter__(self) -> ViconDssdkSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def latest(self) -> MocapFrame | None:
        if self.client is None:
            raise MocapError(f"Vicon {self.host}: source is not open")
        c = self.client
        try:
            c.GetFrame()
            fn = int(c.GetFrameNumber())
            xyz_mm, occluded = c.GetSegmentGlobalTranslation(self.subject, self.segment)
            latency = float(c.GetLatencyTotal()) if hasattr(c, "GetLatencyTotal") else 0.0
        except Exception as exc:
            self.n_errors += 1
            self._consecutive += 1
            if self._consecutive > self.max_consecutive_errors:
                raise MocapError(
                    f"Vicon {self.host}: {self._consecutive} consecutive errors, last: {exc}"
                ) from None
            return None
        self._consecutive = 0
        last = self._last
        if last is not None and fn == last.frame:
            self.n_repeated += 1
            return last
        if last is not None and fn > last.frame + 1:
            self.n_dropped += fn - last.frame - 1
        self.n_frames += 1
        if occluded:
            self.n_occluded += 1
        pos = np.full(3, np.nan) if occluded else np.asarray(xyz_mm, dtype=float) * 1e-3
        self._last = MocapFrame(
            t_s=fn / self.rate_hz, frame=fn, position_m=pos, host_t_s=self.clock.now() - latency
        )
        return self._last
