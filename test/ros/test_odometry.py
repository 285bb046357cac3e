"""The simulator's nav_msgs/Odometry (blf_sim.viz.odometry) against REP 103/105 written out by
hand: the pose in world, the twist in the robot's base_link (body) frame."""

import numpy as np
from builtin_interfaces.msg import Time

from blf_sim.viz import odometry


def quaternion_matrix(x, y, z, w):
    """The rotation matrix of a unit quaternion (x, y, z, w) (the textbook formula)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def euler_zyx(phi, theta, psi):
    """Rz(psi) Ry(theta) Rx(phi), each factor written out."""
    rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    ry = np.array([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]])
    rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_odometry_is_the_state_in_rep_103_105_frames():
    rng = np.random.default_rng(4)
    for _ in range(20):
        x = rng.normal(size=12)
        x[6:9] = rng.uniform(-1.2, 1.2, size=3)
        od = odometry(Time(), x, "agent_2/base_link")
        assert od.header.frame_id == "world" and od.child_frame_id == "agent_2/base_link"
        p, q = od.pose.pose.position, od.pose.pose.orientation
        np.testing.assert_allclose([p.x, p.y, p.z], x[0:3])
        R = euler_zyx(*x[6:9])
        np.testing.assert_allclose(quaternion_matrix(q.x, q.y, q.z, q.w), R, atol=1e-12)
        tw = od.twist.twist
        # the body-frame velocity turned back into world is the state's velocity
        np.testing.assert_allclose(R @ [tw.linear.x, tw.linear.y, tw.linear.z], x[3:6], atol=1e-12)
        np.testing.assert_allclose([tw.angular.x, tw.angular.y, tw.angular.z], x[9:12])
    # a level quadcopter yawed by psi flying along world x has body velocity (cos psi, -sin psi) v
    x = np.zeros(12)
    x[8], x[3] = 0.5, 2.0
    tw = odometry(Time(), x, "a").twist.twist
    want = [2 * np.cos(0.5), -2 * np.sin(0.5), 0]
    np.testing.assert_allclose([tw.linear.x, tw.linear.y, tw.linear.z], want, atol=1e-12)
