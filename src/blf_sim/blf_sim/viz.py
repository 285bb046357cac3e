"""RViz output of the simulator node: per agent a ``geometry_msgs/PoseStamped`` and a
``nav_msgs/Path`` trail, and a ``visualization_msgs/MarkerArray`` of the desired positions and
the formation's edges, all in the fixed frame ``world`` (the paper's inertial frame, z up:
REP 103's ENU convention)."""

from collections import deque

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Path
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from blf_ros import wire as bw


class Viz:
    """The RViz publishers of a simulator *node* for the agents of *graph* on *topics*
    (blf_ros.interface.SwarmTopics), with what each published (for metrics.json ``published``).

    Parameters
    ----------
    node : rclpy.node.Node
    topics : blf_ros.interface.SwarmTopics
    graph : blf_core.model.graph.Graph
    depth : int
        History depth of the pose and marker topics (the MCAP recorder may lag that far).
    trail_length : int
        Poses in each agent's trail.
    """

    PATH_EVERY = 10
    """A trail is published every this many pose samples (a Path of trail_length poses is large)."""

    def __init__(self, node, topics, graph, depth, trail_length):
        self.graph = graph
        self.ids = list(graph.agent_ids)
        self.index = {a: i for i, a in enumerate(self.ids)}
        self.pub_pose = {a: node.create_publisher(PoseStamped, topics.agent(a, "pose"), depth) for a in self.ids}
        self.pub_path = {a: node.create_publisher(Path, topics.agent(a, "path"), 1) for a in self.ids}
        self.pub_markers = node.create_publisher(MarkerArray, topics.markers, depth)
        self.trail = deque(maxlen=int(trail_length))  # (t, positions, angles)
        self.poses_published = dict.fromkeys(self.ids, 0)
        self.markers_published = 0

    def volatile(self):
        """The volatile publishers a recorder must have matched before the run starts."""
        return [self.pub_markers, *self.pub_pose.values()]

    def publish(self, t, x, pd):
        """Poses, trails and markers for RViz at simulated time *t* (s) of the plant states *x* (N, 12)
        and desired positions *pd* (N, 3), built only for topics somebody subscribes to."""
        self.trail.append((t, x[:, 0:3].copy(), x[:, 6:9].copy()))
        poses = [a for a in self.ids if self.pub_pose[a].get_subscription_count()]
        paths = (
            [a for a in self.ids if self.pub_path[a].get_subscription_count()]
            if len(self.trail) % self.PATH_EVERY == 1
            else []
        )
        markers = self.pub_markers.get_subscription_count() > 0
        if not poses and not markers and not paths:
            return
        stamp = Time()
        bw.stamp_of(stamp, t)
        for a in poses:
            i = self.index[a]
            self.pub_pose[a].publish(_pose(stamp, x[i, 0:3], x[i, 6:9]))
            self.poses_published[a] += 1
        for a in paths:
            i = self.index[a]
            path = Path()
            path.header.stamp, path.header.frame_id = stamp, FRAME
            for tk, pos, ang in self.trail:
                st = Time()
                bw.stamp_of(st, tk)
                path.poses.append(_pose(st, pos[i], ang[i]))
            self.pub_path[a].publish(path)
        if not markers:
            return
        arr = MarkerArray()
        desired = Marker(ns="desired", id=0, type=Marker.SPHERE_LIST, action=Marker.ADD)
        desired.header.stamp, desired.header.frame_id = stamp, FRAME
        desired.scale.x = desired.scale.y = desired.scale.z = 0.15
        desired.color = ColorRGBA(r=0.1, g=0.4, b=1.0, a=0.8)
        desired.pose.orientation.w = 1.0
        desired.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in pd]
        edges = Marker(ns="formation_edges", id=1, type=Marker.LINE_LIST, action=Marker.ADD)
        edges.header.stamp, edges.header.frame_id = stamp, FRAME
        edges.scale.x = 0.03
        edges.color = ColorRGBA(r=1.0, g=0.5, b=0.0, a=0.9)
        edges.pose.orientation.w = 1.0
        for i, j, _ in self.graph.edges():
            edges.points += [
                Point(x=float(x[i, 0]), y=float(x[i, 1]), z=float(x[i, 2])),
                Point(x=float(x[j, 0]), y=float(x[j, 1]), z=float(x[j, 2])),
            ]
        arr.markers = [desired, edges]
        self.pub_markers.publish(arr)
        self.markers_published += 1


FRAME = "world"
"""The fixed frame of poses, trails and markers: the paper's inertial frame, z up (REP 103)."""


def _pose(stamp, position, angles):
    """geometry_msgs/PoseStamped in FRAME of a position (m) and Z-Y-X Euler angles (rad)."""
    ps = PoseStamped()
    ps.header.stamp, ps.header.frame_id = stamp, FRAME
    ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = (float(v) for v in position)
    qx, qy, qz, qw = _quaternion(*angles)
    ps.pose.orientation.x, ps.pose.orientation.y = qx, qy
    ps.pose.orientation.z, ps.pose.orientation.w = qz, qw
    return ps


def _quaternion(phi, theta, psi):
    """Z-Y-X Euler angles -> quaternion (x, y, z, w)."""
    cr, sr = np.cos(phi / 2), np.sin(phi / 2)
    cp, sp = np.cos(theta / 2), np.sin(theta / 2)
    cy, sy = np.cos(psi / 2), np.sin(psi / 2)
    return (
        float(sr * cp * cy - cr * sp * sy),
        float(cr * sp * cy + sr * cp * sy),
        float(cr * cp * sy - sr * sp * cy),
        float(cr * cp * cy + sr * sp * sy),
    )
