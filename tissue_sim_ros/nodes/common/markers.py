"""RViz / Foxglove markers of the tissue: surface patch, indentation, force arrow.

Pure message construction from numbers the loop already has (geometry, depth, force); no
physics. Three markers in the wrench's frame, namespace ``tissue``:

* id 0 ``surface``: the undeformed surface, a thin square patch centred on the surface
  point, normal to the surface normal;
* id 1 ``indentation``: a cylinder from the undeformed surface down to the tool tip, as long
  as the depth (hidden, ``DELETE``, out of contact);
* id 2 ``force``: an arrow from the tool tip along the outward normal, ``force * scale``
  long (m), the force the tissue pushes the tool with.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

SURFACE, INDENTATION, FORCE = 0, 1, 2


def _quaternion_z_to(n) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation taking +z onto the unit vector ``n``."""
    x, y, z = n
    if z < -1.0 + 1e-12:
        return (1.0, 0.0, 0.0, 0.0)  # half a turn about x
    w = 1.0 + z
    norm = math.sqrt(w * w + y * y + x * x)
    return (-y / norm, x / norm, 0.0, w / norm)


class TissueMarkers:
    """One reusable MarkerArray, updated in place per publish.

    Parameters
    ----------
    scale_m_per_n : float
        Arrow length per newton (m/N).
    patch_m : float
        Edge of the surface patch (m).
    """

    def __init__(self, scale_m_per_n: float = 0.01, patch_m: float = 0.05) -> None:
        self.scale_m_per_n = float(scale_m_per_n)
        self.patch_m = float(patch_m)
        self.array = MarkerArray()
        colours = {SURFACE: (0.95, 0.6, 0.6, 0.5), INDENTATION: (0.8, 0.2, 0.2, 0.8),
                   FORCE: (0.1, 0.4, 0.95, 1.0)}
        types = {SURFACE: Marker.CUBE, INDENTATION: Marker.CYLINDER, FORCE: Marker.ARROW}
        names = {SURFACE: 'surface', INDENTATION: 'indentation', FORCE: 'force'}
        for mid in (SURFACE, INDENTATION, FORCE):
            m = Marker()
            m.ns, m.id, m.type = f'tissue/{names[mid]}', mid, types[mid]
            m.color.r, m.color.g, m.color.b, m.color.a = colours[mid]
            m.pose.orientation.w = 1.0
            self.array.markers.append(m)
        arrow = self.array.markers[FORCE]
        arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.0015, 0.003, 0.004  # shaft, head (m)
        arrow.points = [Point(), Point()]

    def update(self, stamp, frame_id: str, surface_point_m, normal, tip_m, depth_m: float,
               force_n: float) -> MarkerArray:
        """Set every marker for one instant; return the array to publish.

        Parameters
        ----------
        stamp : builtin_interfaces/Time
            The wrench's stamp (copied).
        frame_id : str
            The wrench's frame.
        surface_point_m, normal : sequence of 3 float
            Undeformed surface point (m) and unit outward normal.
        tip_m : sequence of 3 float
            Tool tip position the force belongs to (m).
        depth_m : float
            Indentation (m, > 0 in contact).
        force_n : float
            Force along the normal (N).
        """
        q = _quaternion_z_to(normal)
        for m in self.array.markers:
            m.header.stamp.sec, m.header.stamp.nanosec = stamp.sec, stamp.nanosec
            m.header.frame_id = frame_id
        patch = self.array.markers[SURFACE]
        patch.action = Marker.ADD
        patch.pose.position.x, patch.pose.position.y, patch.pose.position.z = surface_point_m
        o = patch.pose.orientation
        o.x, o.y, o.z, o.w = q
        patch.scale.x = patch.scale.y = self.patch_m
        patch.scale.z = 0.0005
        dent = self.array.markers[INDENTATION]
        if depth_m > 0.0:
            dent.action = Marker.ADD
            half = 0.5 * depth_m
            p = dent.pose.position
            p.x, p.y, p.z = (tip_m[i] + half * normal[i] for i in range(3))
            o = dent.pose.orientation
            o.x, o.y, o.z, o.w = q
            dent.scale.x = dent.scale.y = 0.004
            dent.scale.z = depth_m
        else:
            dent.action = Marker.DELETE
        arrow = self.array.markers[FORCE]
        arrow.action = Marker.ADD
        length = max(force_n, 0.0) * self.scale_m_per_n
        a, b = arrow.points
        a.x, a.y, a.z = (float(v) for v in tip_m)
        b.x, b.y, b.z = (tip_m[i] + length * normal[i] for i in range(3))
        return self.array
