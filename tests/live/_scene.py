"""Shared helpers of the live tests: a simulated insertion seen by synthetic transverse frames."""

from __future__ import annotations

import signal
import time

import numpy as np
import pyigtl

from needlebend.experiments.presets import PRESETS
from needlebend.imaging.synthetic import TransverseScene, transverse_frame
from needlebend.live import LiveConfig
from needlebend.model.lumped import LumpedModel

SP = 0.1e-3  # m per pixel
AXIS_PX = (48.0, 40.0)
ORIGIN_MM = np.array([-20.0, 5.0, 30.0])
WAIT = 5.0  # s, the bound on every network wait
PRESET = PRESETS["biological"]
AXIS_R = ORIGIN_MM[0] + 0.1 * AXIS_PX[0]  # RAS R of the unbent axis, mm


def image_matrix(depth_m: float) -> np.ndarray:
    """IJK-to-RAS (mm) of a probe following the tip: i -> R, j -> -S, normal -> A."""
    m = np.eye(4)
    m[:3, 0] = [0.1, 0.0, 0.0]
    m[:3, 1] = [0.0, 0.0, -0.1]
    m[:3, 2] = [0.0, 1.0, 0.0]
    m[:3, 3] = ORIGIN_MM + [0.0, depth_m * 1e3, 0.0]
    return m


def config(**kw) -> LiveConfig:
    kw.setdefault("depth_axis", (0.0, 1.0, 0.0))
    return LiveConfig(LumpedModel(PRESET.needle, 50), tip_load=PRESET.tip_load, **kw)


class Frames:
    """Synthetic transverse frames with correlated speckle."""

    def __init__(self, shape=(128, 192), seed=1):
        self.scene = TransverseScene(shape_px=shape, pixel_spacing_m=SP)
        self.rng = np.random.default_rng(seed)
        self.w = None

    def __call__(self, deflection_m: float, visible: float = 1.0) -> np.ndarray:
        c = (AXIS_PX[0] * SP + deflection_m, AXIS_PX[1] * SP)
        img, self.w = transverse_frame(self.scene, c, self.rng, visible, self.w)
        return img


def image_msg(img, depth, ts, name="Image_Reference", matrix=None):
    m = image_matrix(depth) if matrix is None else matrix
    return pyigtl.ImageMessage(img[None], ijk_to_world_matrix=m, world_coordinate_system="ras",
                               timestamp=ts, device_name=name)


def depth_msg(depth, ts):
    m = np.eye(4)
    m[1, 3] = depth * 1e3
    return pyigtl.TransformMessage(m, timestamp=ts, device_name="NeedleToReference")


def pyigtl_server(port=0):
    """A pyigtl server on a loopback port; the process's signal handlers are left as they were."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        srv = pyigtl.OpenIGTLinkServer(port=port, local_server=True)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return srv, srv.server_address[1]


def wait_until(pred, timeout=WAIT):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return False


def status_dict(text: str) -> dict:
    return dict(kv.split("=", 1) for kv in text.split("; "))
