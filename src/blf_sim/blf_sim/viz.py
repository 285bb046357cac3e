"""RViz output of the simulator node: per agent a ``geometry_msgs/PoseStamped``, a
``nav_msgs/Odometry`` and a ``nav_msgs/Path`` trail, and a ``visualization_msgs/MarkerArray`` of
the desired positions and the formation's edges, all in the fixed frame ``world`` (the paper's
inertial frame, z up: REP 103's ENU convention).

The odometry (``<name>/odom``) is what a robot's state estimator publishes (REP 105): the pose
of ``<name>/base_link`` (x forward, y left, z up: the paper's body frame) in ``world``, and its
twist in ``<name>/base_link``: the body-frame velocity R^T v (R = Rz(psi) Ry(theta) Rx(phi),
eq. 8's rotation) and the body rates p, q, r of eq. (6). The simulator knows the state exactly:
the covariances are 0."""

from collections import deque

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Odometry, Path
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
        self.pub_odom = {a: node.create_publisher(Odometry, topics.agent(a, "odom"), depth) for a in self.ids}
        self.child = {a: f"{graph.name(a)}/base_link" for a in self.ids}
        self.pub_path = {a: node.create_publisher(Path, topics.agent(a, "path"), 1) for a in self.ids}
        self.pub_markers = node.create_publisher(MarkerArray, topics.markers, depth)
        self.trail = deque(maxlen=int(trail_length))  # (t, positions, angles)
        self.poses_published = dict.fromkeys(self.ids, 0)
        self.odom_published = dict.fromkeys(self.ids, 0)
        self.markers_published = 0

    def volatile(self):
        """The volatile publishers a recorder must have matched before the run starts."""
        return [self.pub_markers, *self.pub_pose.values(), *self.pub_odom.values()]

    def publish(self, t, x, pd):
        """Poses, trails and markers for RViz at simulated time *t* (s) of the plant states *x* (N, 12)
        and desired positions *pd* (N, 3), built only for topics somebody subscribes to."""
        self.trail.append((t, x[:, 0:3].copy(), x[:, 6:9].copy()))
        poses = [a for a in self.ids if self.pub_pose[a].get_subscription_count()]
        odoms = [a for a in self.ids if self.pub_odom[a].get_subscription_count()]
        paths = (
            [a for a in self.ids if self.pub_path[a].get_subscription_count()]
            if len(self.trail) % self.PATH_EVERY == 1
            else []
        )
        markers = self.pub_markers.get_subscription_count() > 0
        if not poses and not markers and not paths and not odoms:
            return
        stamp = Time()
        bw.stamp_of(stamp, t)
        for a in poses:
            i = self.index[a]
            self.pub_pose[a].publish(_pose(stamp, x[i, 0:3], x[i, 6:9]))
            self.poses_published[a] += 1
        for a in odoms:
            self.pub_odom[a].publish(odometry(stamp, x[self.index[a]], self.child[a]))
            self.odom_published[a] += 1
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


def odometry(stamp, x, child):
    """nav_msgs/Odometry of one agent's state *x* (12,): the pose in FRAME, the twist in *child*."""
    od = Odometry()
    od.header.stamp, od.header.frame_id, od.child_frame_id = stamp, FRAME, child
    p = od.pose.pose
    p.position.x, p.position.y, p.position.z = (float(v) for v in x[0:3])
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = _quaternion(*x[6:9])
    v = rotation(*x[6:9]).T @ x[3:6]  # the world-frame velocity in the body frame
    tw = od.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = (float(c) for c in v)
    tw.angular.x, tw.angular.y, tw.angular.z = (float(c) for c in x[9:12])
    return od


def rotation(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi): body to world (eq. 8's thrust direction is its third column)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cs, ss = np.cos(psi), np.sin(psi)
    return np.array(
        [
            [cs * ct, cs * st * sf - ss * cf, cs * st * cf + ss * sf],
            [ss * ct, ss * st * sf + cs * cf, ss * st * cf - cs * sf],
            [-st, ct * sf, ct * cf],
        ]
    )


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
