"""Build Foxglove well-known protobuf messages from numpy arrays (world frame ENU, metres).

Kept apart from the recorder so the runner, the replay and the tests all draw the same scene.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

Vec = Sequence[float] | np.ndarray  # a point or quaternion: a list or an array

WORLD = "world"

LOG_LEVELS = {"debug": Log.DEBUG, "info": Log.INFO, "warning": Log.WARNING,
              "error": Log.ERROR, "fatal": Log.FATAL}

PALETTE = [
    (0.90, 0.30, 0.24), (0.20, 0.60, 0.86), (0.18, 0.80, 0.44), (0.95, 0.61, 0.07),
    (0.61, 0.35, 0.71), (0.10, 0.74, 0.61), (0.91, 0.49, 0.13), (0.36, 0.42, 0.60),
]


def stamp(t_ns: int) -> Timestamp:
    ts = Timestamp()
    ts.FromNanoseconds(int(t_ns))
    return ts


def color(index: int, alpha: float = 1.0) -> Color:
    r, g, b = PALETTE[index % len(PALETTE)]
    return Color(r=r, g=g, b=b, a=alpha)


def pose(position: Vec, quat_wxyz: Vec = (1.0, 0.0, 0.0, 0.0)) -> Pose:
    w, x, y, z = (float(q) for q in quat_wxyz)
    return Pose(position=Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2])),
                orientation=Quaternion(x=x, y=y, z=z, w=w))


def pose_in_frame(t_ns: int, position: Vec,
                  quat_wxyz: Vec) -> PoseInFrame:
    return PoseInFrame(timestamp=stamp(t_ns), frame_id=WORLD, pose=pose(position, quat_wxyz))


def frame_transform(t_ns: int, child: str, position: Vec,
                    quat_wxyz: Vec) -> FrameTransform:
    p = pose(position, quat_wxyz)
    return FrameTransform(timestamp=stamp(t_ns), parent_frame_id=WORLD, child_frame_id=child,
                          translation=p.position, rotation=p.orientation)


def spheres(t_ns: int, entity_id: str, centres: np.ndarray, radius: float,
            rgba: Color) -> SceneUpdate:
    """Deposition markers: one entity holding many spheres."""
    size = Vector3(x=2 * radius, y=2 * radius, z=2 * radius)
    prims = [SpherePrimitive(pose=pose(c), size=size, color=rgba) for c in np.asarray(centres)]
    entity = SceneEntity(timestamp=stamp(t_ns), frame_id=WORLD, id=entity_id, spheres=prims)
    return SceneUpdate(entities=[entity])


def point_cloud(t_ns: int, points: np.ndarray) -> PointCloud:
    """All deposition so far (x, y, z float32): what a seek in Foxglove shows at once."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float32).reshape(-1, 3))
    fields = [PackedElementField(name=n, offset=4 * i, type=PackedElementField.FLOAT32)
              for i, n in enumerate("xyz")]
    return PointCloud(timestamp=stamp(t_ns), frame_id=WORLD, pose=pose((0, 0, 0)),
                      point_stride=12, fields=fields, data=pts.tobytes())


def line_strip(t_ns: int, entity_id: str, points: np.ndarray, rgba: Color,
               thickness: float = 0.01, segments: bool = False) -> SceneUpdate:
    """A path as a polyline, or (``segments``) as separate segments from point pairs."""
    kind = LinePrimitive.LINE_LIST if segments else LinePrimitive.LINE_STRIP
    line = LinePrimitive(type=kind, pose=pose((0, 0, 0)),
                         thickness=thickness, scale_invariant=False,
                         points=[Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                                 for p in np.asarray(points)],
                         color=rgba)
    entity = SceneEntity(timestamp=stamp(t_ns), frame_id=WORLD, id=entity_id, lines=[line])
    return SceneUpdate(entities=[entity])


def triangle_mesh(t_ns: int, entity_id: str, vertices: np.ndarray, faces: np.ndarray,
                  rgba: Color) -> SceneUpdate:
    """A chunk mesh as a triangle list."""
    v = np.asarray(vertices, dtype=float)
    tri = v[np.asarray(faces).reshape(-1)]
    prim = TriangleListPrimitive(pose=pose((0, 0, 0)), color=rgba,
                                 points=[Point3(x=p[0], y=p[1], z=p[2]) for p in tri.tolist()])
    entity = SceneEntity(timestamp=stamp(t_ns), frame_id=WORLD, id=entity_id, triangles=[prim])
    return SceneUpdate(entities=[entity])


def log(t_ns: int, level: str, name: str, message: str) -> Log:
    return Log(timestamp=stamp(t_ns), level=LOG_LEVELS.get(level, Log.INFO), name=name,
               message=message)
