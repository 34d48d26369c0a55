"""Side-view GIFs of a simulated throw: a recorder to pass as ``run_throw(..., on_step=recorder)``.

The camera looks along +y from the −y side at the cell (x to the right, z up) through pybullet's software
TinyRenderer, so it works in the plant's DIRECT client without a display or OpenGL.

TinyRenderer draws a body that has only a collision shape when that shape is a primitive (box, sphere, …): the table,
the bar, the buckets and the finger's links show as they are. It does not draw convex-hull mesh shapes (found on
pybullet 3.2.7: they are absent from the image and from the segmentation mask). The object and the blade are such
hulls, so the recorder adds a visual-only twin of each (no collision shape, no mass: the physics does not see them)
and moves it onto the real body's centre-of-mass pose before every capture. The twins are primitives (a cylinder or
box for the object, a box for the blade), which is plenty at a few pixels per centimetre.

Framing: unless ``x_range``/``z_range`` are given, the first frame frames the whole throw, from behind the finger's
start (the scoop) to past the far bucket (the landing), and from the table to above the bar. The camera looks a little
from the side and from above (``yaw_deg``, ``pitch_deg``), so that the bar shows as what it is, a bar across the throw
on two uprights, drawn by visual twins (the plant models the bar as a wall from the table up to it, which is not
drawn). A close-up of the object (``inset``, 4 times the scale) follows it in the top-left corner, large enough to see
it tumble.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..domain.port import CONTROL_PERIOD
from ..errors import FlickctlError

OBJECT_RGBA = (1.0, 0.55, 0.0, 1.0)
BAR_RGBA = (0.7, 0.05, 0.05, 1.0)
# the plant's wall under the bar (a high-jump bar: passing under fails too): not drawn
BARRIER_RGBA = (1.0, 1.0, 1.0, 0.0)
INSET_SCALE = 4.0  # the close-up's magnification over the main view
BLADE_RGBA = (0.25, 0.25, 0.25, 1.0)
FINGER_RGBA = (0.45, 0.45, 0.45, 1.0)


class VideoRecorder:
    """Grabs a frame every ``every`` control periods; ``save(path)`` writes them as a looping GIF.

    Use one recorder per throw (``frames`` keeps counting across throws otherwise). The camera frames
    ``x_range`` × ``z_range`` [m] of the flick frame at y = 0, with equal scale on both axes (the longer side fits).
    """

    def __init__(self, every: int = 10, width: int = 960, height: int = 540,
                 x_range: tuple[float, float] | None = None, z_range: tuple[float, float] | None = None,
                 distance: float = 10.0, yaw_deg: float = 12.0, pitch_deg: float = -6.0, inset: bool = True):
        if every < 1:
            raise FlickctlError(f"every must be at least 1, got {every}", field="every")
        if width < 8 or height < 8:
            raise FlickctlError(f"image size {width}x{height} is too small", field="width/height")
        self.every = int(every)
        self.width = int(width)
        self.height = int(height)
        self.x_range = x_range
        self.z_range = z_range
        self.distance = float(distance)
        self.yaw_deg = float(yaw_deg)
        self.pitch_deg = float(pitch_deg)
        self.inset = bool(inset)
        self.images: list = []  # PIL RGB images, one per captured frame
        self._calls = 0
        self._view = None
        self._proj = None
        self._scene: tuple | None = None  # (client, flight record) the twins were built for
        self._twins: list[tuple[int, int]] = []  # (real body, twin body)

    @property
    def frames(self) -> int:
        return len(self.images)

    @property
    def frame_duration_ms(self) -> float:
        return self.every * CONTROL_PERIOD * 1000.0

    # ----------------------------------------------------------------------------------------------------------
    def __call__(self, plant, state=None) -> None:
        k = self._calls
        self._calls += 1
        if k % self.every == 0:
            self.capture(plant)

    def capture(self, plant) -> None:
        """Render the plant as it is now and keep the frame."""
        from PIL import Image, ImageDraw

        c = plant._client
        if c is None:
            raise FlickctlError("the plant is not connected; nothing to record")
        self._ensure_twins(plant)
        for real, twin in self._twins:
            pos, orn = c.getBasePositionAndOrientation(real)
            c.resetBasePositionAndOrientation(twin, pos, orn)
        if self._view is None:
            self._frame(plant)
            self._view, self._proj = self._camera(self.x_range, self.z_range, self.width, self.height)
        img = self._render(c, self._view, self._proj, self.width, self.height)
        if self.inset:
            (ox, _, oz), _ = c.getBasePositionAndOrientation(plant.obj)
            side = max(16, self.height * 2 // 5)
            z0, z1 = self.z_range or (0.0, 1.0)
            half = (z1 - z0) / 2 / INSET_SCALE * side / self.height
            view, proj = self._camera((ox - half, ox + half), (oz - half, oz + half), side, side)
            close = self._render(c, view, proj, side, side)
            pil = Image.fromarray(img, "RGB")
            pil.paste(Image.fromarray(close, "RGB"), (6, 6))
            d = ImageDraw.Draw(pil)
            d.rectangle([5, 5, 6 + side, 6 + side], outline=(60, 60, 60), width=2)
            d.text((12, 10), f"object, {INSET_SCALE:.0f}x", fill=(60, 60, 60))
            self.images.append(pil)
        else:
            self.images.append(Image.fromarray(img, "RGB"))

    @staticmethod
    def _render(c, view, proj, w, h):
        import numpy as np
        import pybullet as p

        w_, h_, rgba, _, _ = c.getCameraImage(w, h, view, proj, renderer=p.ER_TINY_RENDERER)
        return np.ascontiguousarray(np.reshape(np.asarray(rgba, dtype=np.uint8), (h_, w_, 4))[:, :, :3])

    def _frame(self, plant) -> None:
        """The whole throw: from behind the finger's start to past the far bucket, the table to above the bar."""
        if self.x_range is not None and self.z_range is not None:
            return
        c = plant._client
        (ox, _, _), _ = c.getBasePositionAndOrientation(plant.obj)
        cell = plant.profile.cell
        start = min(ox, c.getBasePositionAndOrientation(plant.blade)[0][0]) - 0.25
        if getattr(plant, "bar", -1) >= 0:
            end = max(b.range + b.opening_diameter / 2 for b in cell.buckets) + 0.15
            top = cell.bar.height + 0.3
        else:
            end, top = 1.2, 0.8
        x0, x1 = self.x_range or (start, end)
        aspect = self.width / self.height
        z0 = -0.12  # the table's front edge and the buckets' near rims, seen a little from above
        z1 = max(top, z0 + (x1 - x0) / aspect)
        if self.z_range is None:
            self.z_range = (z0, z1)
        if self.x_range is None:  # widen x to the picture's aspect around the throw
            half = max((x1 - x0) / 2, (z1 - z0) / 2 * aspect)
            cx = (x0 + x1) / 2
            self.x_range = (cx - half, cx + half)

    def save(self, path: str | Path) -> Path:
        """Write the frames as an animated GIF (frame duration every × 2 ms, looping) and return its path.

        GIF stores delays in 10 ms steps, so a duration below 10 ms (every < 5) plays as fast as the viewer allows.
        """
        out = Path(path)
        if not self.images:
            raise FlickctlError("no frames were recorded", file=str(out))
        first, *rest = self.images
        first.save(out, format="GIF", save_all=True, append_images=rest, duration=round(self.frame_duration_ms),
                   loop=0)
        return out

    # ----------------------------------------------------------------------------------------------------------
    def _camera(self, x_range, z_range, width, height):
        """A distant, narrow camera (nearly orthographic: TinyRenderer draws nothing with an orthographic matrix)
        on the middle of ``x_range`` x ``z_range`` at y = 0, turned by yaw and pitch, the longer side fitting."""
        import pybullet as p

        (x0, x1), (z0, z1) = x_range, z_range
        aspect = width / height
        half_h = max((z1 - z0) / 2, (x1 - x0) / 2 / aspect)
        cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
        d = self.distance
        view = p.computeViewMatrixFromYawPitchRoll([cx, 0.0, cz], d, self.yaw_deg, self.pitch_deg, 0.0, 2)
        fov = math.degrees(2.0 * math.atan(half_h / d))
        proj = p.computeProjectionMatrixFOV(fov, aspect, max(0.1, d - 3.0), d + 3.0)
        return view, proj

    def _ensure_twins(self, plant) -> None:
        """Build the twins once per plant reset (``resetSimulation`` removes them with everything else)."""
        c = plant._client
        scene = (c, plant.flight)  # the plant makes a new flight record on every reset
        if self._scene is not None and self._scene[0] is c and self._scene[1] is plant.flight:
            return
        import pybullet as p

        self._twins = []
        o = plant.obj_spec
        # the object: its geometric centre sits at −com_offset in its centre-of-mass frame
        off = [-o.com_offset[0], -o.com_offset[1], 0.0]
        if o.shape == "disc":
            vis = c.createVisualShape(p.GEOM_CYLINDER, radius=o.diameter / 2, length=o.thickness,
                                      rgbaColor=OBJECT_RGBA, visualFramePosition=off)
        else:
            vis = c.createVisualShape(p.GEOM_BOX, halfExtents=[o.length / 2, o.width / 2, o.thickness / 2],
                                      rgbaColor=OBJECT_RGBA, visualFramePosition=off)
        self._twins.append((plant.obj, self._twin_body(c, vis)))
        # the blade: its centre of mass is the middle of the blade plate, which lies along the blade angle
        g = plant.profile.finger.geometry
        vis = c.createVisualShape(p.GEOM_BOX, halfExtents=[g.blade_length / 2, g.width / 2, g.blade_thickness / 2],
                                  rgbaColor=BLADE_RGBA,
                                  visualFrameOrientation=p.getQuaternionFromEuler([0.0, -g.blade_angle, 0.0]))
        self._twins.append((plant.blade, self._twin_body(c, vis)))
        # the finger's links are drawn from their boxes but default to white; darken them against the background
        for link in range(c.getNumJoints(plant.body)):
            c.changeVisualShape(plant.body, link, rgbaColor=FINGER_RGBA)
        bar_body = getattr(plant, "bar", -1)
        if bar_body >= 0:
            # the bar as the bar: its cross-section across the throw (1 m, as the plant's barrier) on two uprights
            bar = plant.profile.cell.bar
            t = bar.thickness
            c.changeVisualShape(bar_body, -1, rgbaColor=BARRIER_RGBA)
            top = c.createVisualShape(p.GEOM_BOX, halfExtents=[t / 2, 0.5, t / 2], rgbaColor=BAR_RGBA)
            c.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=top,
                              basePosition=[bar.x, 0.0, bar.height - t / 2])
            for y in (-0.5, 0.5):
                post = c.createVisualShape(p.GEOM_BOX, halfExtents=[t / 4, t / 4, bar.height / 2],
                                           rgbaColor=BAR_RGBA)
                c.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=post,
                                  basePosition=[bar.x, y, bar.height / 2])
        self._scene = scene

    @staticmethod
    def _twin_body(c, visual: int) -> int:
        return c.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=visual,
                                 basePosition=[0.0, 0.0, -10.0])
