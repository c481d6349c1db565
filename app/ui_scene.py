"""The explorer's main view: the swimmer seen from above, in the z = 0 plane, under stable scene paths.

- `/swimmer/link{i}`: a frame per link, moved every animation frame, with children `fill` (the ellipse), `outline`
  and, for every link but the last, `hinge` (a dot at the middle of the gap to the next link);
- `/swimmer/path` (the centroid's path over the cycle) and `/swimmer/centroid`;
- `/flow/vorticity` (the latest vorticity frame of a fluid job, an image in world coordinates under the swimmer) and
  `/flow/body` (that frame's body outline);
- `/grid`.

Redraws replace nodes under the same names (idempotent); nothing is sent while nothing moves, so the browser (which
renders on demand) idles. The camera looks straight down the z axis with a narrow field of view from far away: a
top-down view without visible perspective (viser has no orthographic camera).
"""
from __future__ import annotations

import math

import numpy as np
import viser

from swimopt.solver.body import BodyConfig

HEAD_COLOR, LINK_COLOR, EDGE_COLOR, HINGE_COLOR, PATH_COLOR = (230, 120, 30), (45, 105, 185), (20, 30, 50), \
    (15, 15, 15), (200, 40, 40)
CAMERA_FOV = math.radians(4.0)
VIEW_HEIGHT = 5.0          # case units (2a) visible from top to bottom at the start
FLOW_Z = -0.01             # the flow image lies just under the swimmer
LOOK_X = 1.0


GRID_HALF_WIDTH = 10.0     # the grid under the swimmer: lines every GRID_CELL (2a), darker every 2 GRID_CELL
GRID_CELL = 0.5


def grid_lines(half_width: float, step: float, offset: float = 0.0) -> np.ndarray:
    """(n, 2, 3) segments of the lines x, y = -half_width + offset + k step inside [-half_width, half_width]^2, z = 0.
    Line segments rather than Viser's grid, whose shader runs for every pixel of the view at every redraw (a tenth of
    a core at 1 frame per second when the browser renders WebGL in software)."""
    ticks = np.arange(-half_width + offset, half_width + 1e-9, step)
    lo, hi = np.full_like(ticks, -half_width), np.full_like(ticks, half_width)
    zero = np.zeros_like(ticks)
    vertical = np.stack([np.stack([ticks, lo, zero], 1), np.stack([ticks, hi, zero], 1)], 1)
    horizontal = np.stack([np.stack([lo, ticks, zero], 1), np.stack([hi, ticks, zero], 1)], 1)
    return np.concatenate([vertical, horizontal])


class SwimmerScene:
    def __init__(self, server: viser.ViserServer):
        self.server = server
        scene = server.scene
        scene.set_up_direction("+y")
        scene.configure_default_lights(enabled=True, cast_shadow=False)  # a flat scene: shadow maps only cost
        distance = 0.5 * VIEW_HEIGHT / math.tan(0.5 * CAMERA_FOV)
        camera = server.initial_camera
        camera.fov = CAMERA_FOV
        camera.near, camera.far = 0.1 * distance, 10.0 * distance
        camera.position = (LOOK_X, 0.0, distance)      # the swimmer left of the centre, clear of the panel
        camera.look_at = (LOOK_X, 0.0, 0.0)
        camera.up = (0.0, 1.0, 0.0)
        scene.add_frame("/grid", show_axes=False, position=(0.0, 0.0, 2 * FLOW_Z))
        for name, offset, colour in (("cells", GRID_CELL, (205, 205, 205)), ("sections", 0.0, (150, 150, 150))):
            scene.add_line_segments(f"/grid/{name}", grid_lines(GRID_HALF_WIDTH, 2 * GRID_CELL, offset), colour,
                                    thickness=1.0, thickness_units="screen")
        self.root = scene.add_frame("/swimmer", show_axes=False)
        self.links: list[viser.FrameHandle] = []
        self.centroid = scene.add_icosphere("/swimmer/centroid", radius=0.035, color=PATH_COLOR)
        self.flow_root = scene.add_frame("/flow", show_axes=False)
        self.flow: viser.ImageHandle | None = None
        self.body: BodyConfig | None = None
        self.frames_drawn = 0

    def draw_body(self, body: BodyConfig) -> None:
        """The link shapes (each in its own frame) and hinges; only when the body changed."""
        if body == self.body:
            return
        scene = self.server.scene
        local = body.outline(np.zeros((body.n_links, 3)), n_points=64)       # each link's shape in its frame
        for i in range(body.n_links):
            if i == len(self.links):
                self.links.append(scene.add_frame(f"/swimmer/link{i}", show_axes=False))
            pts = np.concatenate([local[i], np.zeros((len(local[i]), 1))], axis=1)
            color = HEAD_COLOR if i == 0 else LINK_COLOR
            verts = np.vstack([[0.0, 0.0, 0.0], pts])
            k = np.arange(1, len(pts) + 1)
            faces = np.stack([np.zeros_like(k), k, np.where(k == len(pts), 1, k + 1)], axis=1)
            scene.add_mesh_simple(f"/swimmer/link{i}/fill", verts, faces, color=color, opacity=1.0, side="double",
                                  flat_shading=True, cast_shadow=False, receive_shadow=False)
            edge = pts + np.array([0.0, 0.0, 0.002])
            scene.add_line_segments(f"/swimmer/link{i}/outline", np.stack([edge, np.roll(edge, -1, axis=0)], 1),
                                    EDGE_COLOR, thickness=2.5, thickness_units="screen")
            hinge = scene.get_handle_by_name(f"/swimmer/link{i}/hinge")
            if i < body.n_links - 1:
                scene.add_icosphere(f"/swimmer/link{i}/hinge", radius=max(0.5 * body.gap, 0.03), color=HINGE_COLOR,
                                    position=(-(float(body.a[i]) + body.e), 0.0, 0.004))
            elif hinge is not None:
                hinge.remove()
        while len(self.links) > body.n_links:
            self.links.pop().remove()
        self.body = body

    def draw_path(self, centroid: np.ndarray) -> None:
        path = np.concatenate([centroid, np.zeros((len(centroid), 1))], axis=1)
        self.server.scene.add_line_segments("/swimmer/path", np.stack([path[:-1], path[1:]], axis=1), PATH_COLOR,
                                            thickness=2.0, thickness_units="screen")

    def place(self, pose: np.ndarray, centroid: np.ndarray) -> None:
        """Put every link at its pose (x, y, theta) and the centroid marker, in one message batch."""
        with self.server.atomic():
            for frame, (x, y, th) in zip(self.links, pose):
                frame.position = (float(x), float(y), 0.0)
                frame.wxyz = (math.cos(th / 2), 0.0, 0.0, math.sin(th / 2))
            self.centroid.position = (float(centroid[0]), float(centroid[1]), 0.006)
        self.frames_drawn += 1

    def show_flow(self, rgb: np.ndarray, box: dict, outlines: np.ndarray | None = None) -> None:
        """An image (row 0 at the box's y0) covering `box` ({"x": [x0, x1], "y": [y0, y1]}, case units) under the
        swimmer, and the body outline of the same frame."""
        (x0, x1), (y0, y1) = box["x"], box["y"]
        self.flow = self.server.scene.add_image("/flow/vorticity", rgb, render_width=float(x1 - x0),
                                                render_height=float(y1 - y0), format="jpeg", jpeg_quality=85,
                                                position=(0.5 * (x0 + x1), 0.5 * (y0 + y1), FLOW_Z))
        if outlines is not None:
            pts = np.concatenate([outlines, np.full(outlines.shape[:-1] + (1,), 0.5 * FLOW_Z)], axis=-1)
            segs = np.concatenate([np.stack([o, np.roll(o, -1, axis=0)], 1) for o in pts])
            self.server.scene.add_line_segments("/flow/body", segs, EDGE_COLOR, thickness=1.5, thickness_units="screen")
