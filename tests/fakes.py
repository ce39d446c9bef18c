"""Fake V4L2 cameras for tests (this machine has no /dev/video*).

``FakeCaptureFactory`` stands in for ``cv2.VideoCapture(index, apiPreference)``. Each fake
device has a driver that grants its own size (to check ``granted`` reports the driver, not
the request), draws a frame counter into every image, can stop after N grabs (a device that
stops mid-run) and logs every call, shared across devices, so the grab/retrieve order of a
stereo pair can be checked. A device given ``stamp`` answers ``CAP_PROP_POS_MSEC`` as
OpenCV's V4L2 backend does: the buffer timestamp of the last grabbed frame in ms (0 before
the first grab).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable

import cv2
import numpy as np


STEP = 7  # grey levels between consecutive counters: survives MJPG compression


def read_video_frames(path, limit: int | None = None) -> list[np.ndarray]:
    """Every frame cv2 can decode from the video at ``path`` (not trusting its header), or
    its first ``limit``."""
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened(), f"{path} does not open"
    frames = []
    while limit is None or len(frames) < limit:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames


def counter_image(counter: int, size: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) uint8, flat: B = counter * STEP (mod 256), G = counter // 256, R = 77."""
    w, h = size
    img = np.zeros((h, w, 3), np.uint8)
    img[:, :, 0] = (counter * STEP) % 256
    img[:, :, 1] = (counter // 256) % 256
    img[:, :, 2] = 77
    return img


def image_counter(img: np.ndarray) -> int:
    """Exact counter of an uncompressed counter_image (STEP is invertible mod 256)."""
    inverse = pow(STEP, -1, 256)
    return (int(img[0, 0, 0]) * inverse) % 256 + 256 * int(img[0, 0, 1])


def decoded_counter(img: np.ndarray) -> int:
    """Counter of a counter_image after lossy compression (valid for counters < 256 / STEP)."""
    return int(round(float(img[:, :, 0].mean()) / STEP))


@dataclass
class FakeDevice:
    index: int
    grant: dict[int, float] = field(default_factory=dict)  # prop -> value the driver reports
    stop_after: int | None = None   # grab() fails from this grab on
    undecodable: set[int] = field(default_factory=set)  # grab numbers whose retrieve fails
    refuse_open: bool = False
    on_grab: Callable[[int], None] | None = None  # called with the grab number
    frames: list[np.ndarray] | None = None  # served in turn instead of counter images
    stamp: Callable[[int], float] | None = None  # grab number -> buffer timestamp, seconds


class FakeCapture:
    def __init__(self, device: FakeDevice, api: int, log: list[tuple[str, int]]) -> None:
        self.device = device
        self.api = api
        self.log = log
        self.set_calls: list[tuple[int, float]] = []
        self.props: dict[int, float] = {}
        self.grabs = 0
        self.released = False
        self._grabbed = False

    def isOpened(self) -> bool:
        return not self.device.refuse_open and not self.released

    def set(self, prop: int, value: float) -> bool:
        self.set_calls.append((prop, value))
        self.props[prop] = value
        return True

    def get(self, prop: int) -> float:
        if prop == cv2.CAP_PROP_POS_MSEC and self.device.stamp is not None:
            return 1000.0 * float(self.device.stamp(self.grabs - 1)) if self.grabs else 0.0
        if prop in self.device.grant:
            return float(self.device.grant[prop])
        return float(self.props.get(prop, 0.0))

    def _size(self) -> tuple[int, int]:
        return (int(self.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self.get(cv2.CAP_PROP_FRAME_HEIGHT)))

    def grab(self) -> bool:
        self.log.append(("grab", self.device.index))
        if self.device.stop_after is not None and self.grabs >= self.device.stop_after:
            return False
        if self.device.on_grab is not None:
            self.device.on_grab(self.grabs)
        self.grabs += 1
        self._grabbed = True
        return True

    def retrieve(self) -> tuple[bool, np.ndarray | None]:
        self.log.append(("retrieve", self.device.index))
        if not self._grabbed:
            return False, None
        self._grabbed = False
        if (self.grabs - 1) in self.device.undecodable:
            return False, None
        if self.device.frames:
            return True, self.device.frames[(self.grabs - 1) % len(self.device.frames)].copy()
        return True, counter_image(self.grabs - 1, self._size())

    def read(self) -> tuple[bool, np.ndarray | None]:
        if not self.grab():
            return False, None
        return self.retrieve()

    def release(self) -> None:
        self.released = True


class FakeCaptureFactory:
    """Callable like cv2.VideoCapture; ``add(index, ...)`` declares /dev/video<index>."""

    def __init__(self) -> None:
        self.devices: dict[int, FakeDevice] = {}
        self.log: list[tuple[str, int]] = []
        self.opened: list[FakeCapture] = []
        self.calls: list[tuple[Any, int]] = []

    def add(self, index: int, **kw: Any) -> FakeDevice:
        dev = FakeDevice(index=index, **kw)
        self.devices[index] = dev
        return dev

    def __call__(self, target: Any, api: int) -> FakeCapture:
        self.calls.append((target, api))
        if target not in self.devices:
            raise AssertionError(f"fake factory asked for unknown device {target!r}")
        cap = FakeCapture(self.devices[target], api, self.log)
        self.opened.append(cap)
        return cap

    def capture(self, index: int) -> FakeCapture:
        return next(c for c in reversed(self.opened) if c.device.index == index)

    def check_device(self, path: str) -> str:
        """Stand-in for sources.check_device: declared devices exist, others get the real check."""
        from handrecon.capture import sources

        real = os.path.realpath(path)
        for index in self.devices:
            if real == f"/dev/video{index}":
                return real
        return sources._real_check_device(path)
