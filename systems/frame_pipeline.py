"""Processing latency of the image pipeline, with frames dropped while it is busy
(paper Sec. II: the camera is wired by USB to the base station, which runs the
odometry and the obstacle sectors and sends the vehicle its commands over an xBee
serial link at 115 200 Bd).

A frame captured at t_c reaches the base station after the USB transfer, is processed
for its compute time, and its result reaches the vehicle after the radio link:

    start_k   = t_c + transfer_s
    release_k = start_k + compute_k + link_s

One worker per node processes one frame at a time: a frame whose start falls before
the previous frame's processing has ended (start_k < busy_until) is dropped, never
queued (a node that skips the frames arriving while it computes, as a ROS subscriber
with a queue of one does when the newest frame replaces the waiting one only until the
next one is read; a frame-buffering node would instead start it late). The odometry's compute time is
log-normal, compute_k = median exp(sigma z_k), z_k ~ N(0, 1) from a generator seeded
with (seed, k, 2) for frame k: reproducible, independent of the simulation step and of
the images' noise. The obstacle sectors' is constant (a min over sectors).

The simulation computes a frame's result at its capture instant, with the onboard data
stamped with that instant (what a base station holding the IMU stream receives), and
releases it at release_k: every difference of times inside the estimators (eq. 10, the
1-euro filter, the IMU propagation) is one of capture times, never of arrival times.
:class:`ReleaseQueue` holds the results between their computation and their release.
"""

from dataclasses import dataclass

import numpy as np


@dataclass
class ProcessingLatencyParams:
    """Latency of the off-board image processing (Sec. II) and its frame drops."""

    transfer_s: float = 0.015
    """Camera to base station [s]: a 240 x 320 RGB-D frame over USB 2.0 (~0.3 MB at an
    effective ~30 MB/s is 10 ms) plus the driver's buffering."""
    odometry_compute_median_s: float = 0.020
    """Median time the odometry takes per frame on the base station [s] (DVO runs at 30 Hz
    on one CPU core at 320 x 240, Kerl et al. 2013; ours takes 9-12 ms on one core here)."""
    odometry_compute_sigma: float = 0.3
    """sigma of the log-normal compute time [1]: with the 20 ms median, 4.5 % of the
    processed frames take longer than the 33 ms frame period and the next frame is dropped."""
    sectors_compute_s: float = 0.002
    """Time the obstacle sectors take per frame [s] (constant)."""
    link_s: float = 0.010
    """Base station to vehicle [s]: a 20-byte command at 115 200 Bd is 1.7 ms, plus the
    xBee radios' packetisation and the serial buffers (~5-10 ms)."""
    seed: int = 0
    """Seed of the per-frame compute times."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        for name in ("transfer_s", "odometry_compute_median_s", "odometry_compute_sigma",
                     "sectors_compute_s", "link_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"realism.processing_latency.{name} must be a finite number >= 0, "
                                 f"got {value!r}")

    def odometry_compute_s(self, frame: int) -> float:
        """compute_k of frame ``frame`` (module docstring) [s]."""
        z = np.random.default_rng([self.seed, frame, 2]).standard_normal()
        return float(self.odometry_compute_median_s * np.exp(self.odometry_compute_sigma * z))


def pipeline_step(busy_until: float, t_capture: float, compute_s: float, transfer_s: float,
                  link_s: float) -> tuple[bool, float, float]:
    """(processed, busy_until, release time) of a frame captured at ``t_capture`` on a
    worker busy until ``busy_until`` (module docstring); a dropped frame leaves the
    worker as it was and has no release time (NaN)."""
    start = t_capture + transfer_s
    if start < busy_until - 1e-9:
        return False, busy_until, float("nan")
    done = start + compute_s
    return True, done, done + link_s


@dataclass(frozen=True)
class ReleaseQueue:
    """Results waiting for their release: (release time, values) in release order, the
    first one the latest already released (``initial`` before any). Immutable: each
    operation returns a new queue, so it can live in a Drake abstract state."""

    entries: tuple = ()

    @staticmethod
    def start(values: np.ndarray) -> "ReleaseQueue":
        """A queue whose output is ``values`` until the first release."""
        return ReleaseQueue(((-np.inf, np.array(values, dtype=float)),))

    def push(self, release_s: float, values: np.ndarray, now_s: float) -> "ReleaseQueue":
        """Adds a result released at ``release_s`` (not before any queued one: the
        worker's releases are in capture order) and forgets what ``now_s`` has
        superseded."""
        entries = self._current(now_s)
        if release_s < entries[-1][0]:
            raise ValueError(f"ReleaseQueue: release at {release_s} s before a queued one at "
                             f"{entries[-1][0]} s")
        return ReleaseQueue(entries + ((release_s, np.array(values, dtype=float)),))

    def released(self, now_s: float) -> np.ndarray:
        """The values of the latest result released at or before ``now_s``."""
        return self._current(now_s)[0][1]

    def _current(self, now_s: float) -> tuple:
        """The entries from the latest released at ``now_s`` on."""
        entries = self.entries
        last = 0
        for i, (release, _) in enumerate(entries):
            if release <= now_s + 1e-9:
                last = i
        return entries[last:]


def released_output(queue_state, rows: slice):
    """An output calc serving ``rows`` of the latest released result of the
    ``ReleaseQueue`` kept (in a ``SharedValue``) in abstract state ``queue_state``; its
    prerequisites are the time and that state."""
    def calc(context, output):
        queue = context.get_abstract_state(int(queue_state)).get_value().value
        output.SetFromVector(queue.released(context.get_time())[rows])
    return calc
