"""A taught path's poses in files: CSV, JSON and ASCII PLY, as ``cellctl path export`` writes them.

::

    from cellclient import CellClient

    with CellClient() as cell:
        cell.export_path("paths/edge-coarse", "csv", "edge.csv")

The formats (the same bytes as cellctl's, ``clients/cellctl/teach.h``):

- ``csv``: a header line ``x_mm,y_mm,z_mm,qw,qx,qy,qz,s_mm``, then one row per pose: the
  position [mm] and the unit quaternion (w, x, y, z) of T_base_feature, and the arc length along
  the positions from the first pose [mm].
- ``json``: one object with the path's ``name``, ``display_name``, ``kind`` (``"coarse"`` or
  ``"fine"``), ``edge_model``, ``calibrations``, ``produced_by``, ``create_time`` (RFC 3339),
  ``length_mm``, ``pose_count`` and ``poses``, a list of objects with the csv's columns as keys.
- ``ply``: ASCII PLY 1.0, the positions as vertices (``x y z`` [mm]) with the feature's normal
  (minus the pose's z axis) as ``nx ny nz``, and an edge joining each pair of consecutive poses.

Numbers are written in their shortest form that reads back to the same float.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import IO, List, Tuple

from ._proto import teaching_service_pb2

#: The formats :func:`write_path` writes.
PATH_EXPORT_FORMATS = ("csv", "json", "ply")
#: The columns of a csv export, and the keys of a json export's poses.
POSE_COLUMNS = ("x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz", "s_mm")

_KIND_WORDS = {
    teaching_service_pb2.PATH_KIND_COARSE: "coarse",
    teaching_service_pb2.PATH_KIND_FINE: "fine",
}


@dataclasses.dataclass(frozen=True)
class PoseRow:
    """One pose of a path as exported: T_base_feature's position [mm] and unit quaternion, and
    the arc length from the first pose [mm]."""

    x_mm: float
    y_mm: float
    z_mm: float
    qw: float
    qx: float
    qy: float
    qz: float
    s_mm: float

    def values(self) -> Tuple[float, ...]:
        """The row's numbers in the order of :data:`POSE_COLUMNS`."""
        return dataclasses.astuple(self)

    @property
    def normal(self) -> Tuple[float, float, float]:
        """The feature's normal in the base frame: minus the pose's z axis (unit)."""
        n = math.sqrt(self.qw * self.qw + self.qx * self.qx + self.qy * self.qy
                      + self.qz * self.qz)
        if not n > 0.0:
            return (0.0, 0.0, 0.0)
        w, x, y, z = self.qw / n, self.qx / n, self.qy / n, self.qz / n
        # + 0.0: a component of zero is written "0", not "-0" (as cellctl writes it).
        return (-2.0 * (x * z + w * y) + 0.0, -2.0 * (y * z - w * x) + 0.0,
                -(1.0 - 2.0 * (x * x + y * y)) + 0.0)


def path_kind_word(kind: int) -> str:
    """``"coarse"`` or ``"fine"``; ``"unspecified"`` for another value."""
    return _KIND_WORDS.get(kind, "unspecified")


def path_rows(path: "teaching_service_pb2.Path") -> List[PoseRow]:
    """The path's poses (``feature_poses``, as :meth:`CellClient.get_path` returns them) with
    their arc length."""
    rows: List[PoseRow] = []
    s = 0.0
    previous = None
    for pose in path.feature_poses:
        p, q = pose.position, pose.orientation
        if previous is not None:
            dx, dy, dz = p.x_mm - previous.x_mm, p.y_mm - previous.y_mm, p.z_mm - previous.z_mm
            s += math.sqrt(dx * dx + dy * dy + dz * dz)
        rows.append(PoseRow(p.x_mm, p.y_mm, p.z_mm, q.w, q.x, q.y, q.z, s))
        previous = p
    return rows


def _number(value: float) -> str:
    # Python's repr is the shortest round trip; cellctl (fmt) writes 100 where it writes 100.0.
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def _json_number(value: float) -> str:
    return _number(value) if math.isfinite(value) else "null"


def _json_string(text: str) -> str:
    return json.dumps(text, ensure_ascii=False)


def _write_csv(out: IO[str], rows: List[PoseRow]) -> None:
    out.write(",".join(POSE_COLUMNS) + "\n")
    for row in rows:
        out.write(",".join(_number(v) for v in row.values()) + "\n")


def _write_json(out: IO[str], path: "teaching_service_pb2.Path", rows: List[PoseRow]) -> None:
    created = path.create_time.ToJsonString() if path.HasField("create_time") and (
        path.create_time.seconds or path.create_time.nanos) else None
    out.write("{\n")
    out.write(f'  "name": {_json_string(path.name)},\n')
    out.write(f'  "display_name": {_json_string(path.display_name)},\n')
    out.write(f'  "kind": {_json_string(path_kind_word(path.kind))},\n')
    out.write(f'  "edge_model": {_json_string(path.edge_model)},\n')
    out.write('  "calibrations": [' + ", ".join(_json_string(c) for c in path.calibrations)
              + "],\n")
    out.write(f'  "produced_by": {_json_string(path.produced_by)},\n')
    out.write(f'  "create_time": {"null" if created is None else _json_string(created)},\n')
    out.write(f'  "length_mm": {_json_number(path.length_mm)},\n')
    out.write(f'  "pose_count": {len(rows)},\n')
    out.write('  "poses": [')
    for i, row in enumerate(rows):
        fields = ", ".join(f'"{name}": {_json_number(v)}'
                           for name, v in zip(POSE_COLUMNS, row.values()))
        out.write(("," if i > 0 else "") + "\n    {" + fields + "}")
    out.write("]\n" if not rows else "\n  ]\n")
    out.write("}\n")


def _write_ply(out: IO[str], path: "teaching_service_pb2.Path", rows: List[PoseRow]) -> None:
    model = f", edge model {path.edge_model}" if path.edge_model else ""
    out.write("ply\nformat ascii 1.0\n")
    out.write(f"comment {path.name} ({path_kind_word(path.kind)} path{model})\n")
    out.write("comment vertices: T_base_feature positions [mm]; "
              "normals: minus the feature z axis\n")
    out.write(f"element vertex {len(rows)}\n")
    out.write("property double x\nproperty double y\nproperty double z\n")
    out.write("property double nx\nproperty double ny\nproperty double nz\n")
    out.write(f"element edge {max(len(rows) - 1, 0)}\n")
    out.write("property int vertex1\nproperty int vertex2\nend_header\n")
    for row in rows:
        values = (row.x_mm, row.y_mm, row.z_mm) + row.normal
        out.write(" ".join(_number(v) for v in values) + "\n")
    for i in range(1, len(rows)):
        out.write(f"{i - 1} {i}\n")


def write_path(path: "teaching_service_pb2.Path", format: str, out: IO[str]) -> None:
    """Writes ``path`` with its poses to the text stream ``out`` in ``format`` (``"csv"``,
    ``"json"`` or ``"ply"``; module docstring).

    Raises:
        ValueError: another format.
    """
    rows = path_rows(path)
    fmt = format.lower()
    if fmt == "csv":
        _write_csv(out, rows)
    elif fmt == "json":
        _write_json(out, path, rows)
    elif fmt == "ply":
        _write_ply(out, path, rows)
    else:
        raise ValueError(f"format {format!r} is not one of {', '.join(PATH_EXPORT_FORMATS)}")
