"""Deterministic emulated lab: the host loop and the emulated PLC on one virtual clock.

Real ADS requests still travel over loopback to the :class:`~cdprl.hardware.EmulatedPlc` server, but the
PLC task does not run on wall time: :class:`LockstepClock` is the :class:`~cdprl.hardware.interfaces.Clock`
of the host loop, and waiting on it runs the PLC cycles that fall due (``EmulatedPlc(realtime=False)``).
:class:`LatentLink` gives every ADS read and write the duration of a real TwinCAT ADS access (paper §3.1:
13-17 ms each), drawn from a seeded generator, so the whole timeline (observation cycle t_o, read time t_r,
round trip t_c, eq. 11) is the one a lab would see and is the same bits on every run. The loopback wall
times of the same requests are kept apart (:attr:`LatentLink.wall_s`): they vary from run to run.
"""

from __future__ import annotations

import time

import numpy as np

from cdprl.hardware.interfaces import PlcLink, PlcSample

__all__ = ["LatentLink", "LockstepClock"]


class LockstepClock:
    """Virtual time (s) = the emulated PLC's time; :meth:`sleep` runs the PLC cycles due meanwhile.

    Cycle c of the PLC ends at c * dt; after ``sleep`` to time t every cycle with c * dt <= t has run.
    """

    def __init__(self, plc) -> None:  # plc: EmulatedPlc with realtime=False
        if plc.realtime:
            raise ValueError("LockstepClock drives an EmulatedPlc(realtime=False)")
        self.plc = plc
        self.t = plc.cycle * plc.dt_s

    def now(self) -> float:
        return self.t

    def sleep(self, dt_s: float) -> None:
        if dt_s <= 0:
            return
        self.t += dt_s
        due = int(np.floor(self.t / self.plc.dt_s + 1e-9)) - self.plc.cycle
        if due > 0:
            self.plc.run_cycles(due)


class LatentLink:
    """A :class:`PlcLink` whose read and write each take a modelled ADS time on the virtual clock.

    ``read_state`` returns the PLC state at the moment the read starts (TwinCAT sends the observation of
    that cycle) and then lets ``U(read_ms)`` pass; ``write_compensation`` lets ``U(write_ms)`` pass and then
    delivers the command, which the PLC sees in its next cycle.
    """

    def __init__(
        self,
        link: PlcLink,
        clock: LockstepClock,
        rng: np.random.Generator,
        read_ms: tuple[float, float] = (13.0, 17.0),
        write_ms: tuple[float, float] = (13.0, 17.0),
    ) -> None:
        self.link, self.clock, self.rng = link, clock, rng
        self.read_ms, self.write_ms = tuple(read_ms), tuple(write_ms)
        self.wall_s: list[tuple[str, float]] = []  # ("read" | "write", loopback wall time [s])

    @property
    def target(self) -> str:
        """The wrapped link's PLC target (the key of the one-loop-per-PLC lock)."""
        return str(getattr(self.link, "target", f"link {id(self.link):#x}"))

    def open(self) -> None:
        self.link.open()

    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> LatentLink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def read_state(self) -> PlcSample:
        w = time.perf_counter()
        sample = self.link.read_state()
        self.wall_s.append(("read", time.perf_counter() - w))
        self.clock.sleep(self.rng.uniform(*self.read_ms) * 1e-3)
        return sample

    def write_compensation(self, values_m: np.ndarray, seq: int) -> None:
        self.clock.sleep(self.rng.uniform(*self.write_ms) * 1e-3)
        w = time.perf_counter()
        self.link.write_compensation(values_m, seq)
        self.wall_s.append(("write", time.perf_counter() - w))
