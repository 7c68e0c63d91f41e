"""Test your own controller node against the LASHIP rig -- copy this file and change the node.

Runs as it is, in any environment with the pneumatic_rig package installed (its pytest
plugin brings the ``rig_run`` and ``rig`` fixtures; no launch files, no ROS install)::

    pytest examples/test_my_controller.py            # add -n 2 for pytest-xdist

``rig_run`` builds the LASHIP rig from ``config/laship.yaml`` (plant_simulator and
valve_driver, plus the reference of the scenario) around your node class, runs it in
lockstep simulated time in this process, records every topic into a rosbag2 bag, and
returns the run as numpy arrays with its metrics. When a test fails, the failure report
names the directory where the bag and the plots of the run were left.

Your node is any ``rclpy.node.Node`` subclass that passes ``**kwargs`` on to
``Node.__init__`` (the harness gives it its context, namespace and ``use_sim_time``).
It talks to the rig through the rig topics, relative names, reliable QoS: it
subscribes to ``encoder/position`` (sensor_msgs/JointState, joint ``piston``, [m]) and
``setpoint`` (std_msgs/Float64, [m]) and publishes ``valve_a/duty_cycle`` and
``valve_b/duty_cycle`` (std_msgs/Float64 in [0, 1]); ``control_effort`` is optional.
"""

from __future__ import annotations

from typing import Any

import pytest
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

RIG_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class MyPositionController(Node):
    """A PID position controller for the LASHIP valves (Locateli et al. eq. 6 duty-cycle law).

    Sampled on every encoder reading (1 kHz); dt from the readings' stamps (sim time
    under the harness). Derivative on the measurement, low-pass filtered; integration
    stops while the output saturates.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('my_position_controller', **kwargs)
        self.kp = self.declare_parameter('kp', 1000.0).value  # [1/m]
        self.ki = self.declare_parameter('ki', 70.0).value  # [1/(m s)]
        self.kd = self.declare_parameter('kd', 1.0).value  # [s/m]
        self.tf = self.declare_parameter('derivative_filter_s', 0.01).value
        self.setpoint: float | None = None
        self.integral = 0.0
        self.derivative = 0.0
        self.last: tuple[float, float] | None = None  # (time [s], position [m])
        self.pub_a = self.create_publisher(Float64, 'valve_a/duty_cycle', RIG_QOS)
        self.pub_b = self.create_publisher(Float64, 'valve_b/duty_cycle', RIG_QOS)
        self.pub_u = self.create_publisher(Float64, 'control_effort', RIG_QOS)
        self.create_subscription(Float64, 'setpoint', self.on_setpoint, RIG_QOS)
        self.create_subscription(JointState, 'encoder/position', self.on_position, RIG_QOS)

    def on_setpoint(self, msg: Float64) -> None:
        self.setpoint = msg.data

    def on_position(self, msg: JointState) -> None:
        if self.setpoint is None or not msg.position:
            return
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        x = msg.position[0]
        error = self.setpoint - x
        if self.last is not None and t > self.last[0]:
            dt = t - self.last[0]
            rate = -(x - self.last[1]) / dt  # derivative of the measurement
            self.derivative += dt / (self.tf + dt) * (rate - self.derivative)
        else:
            dt = 0.0
        self.last = (t, x)
        u = self.kp * error + self.ki * self.integral + self.kd * self.derivative
        if -1.0 < u < 1.0:  # conditional integration
            self.integral += error * dt
        u = min(1.0, max(-1.0, u))
        duty_a, duty_b = (1.0, 1.0 - u) if u >= 0.0 else (1.0 + u, 1.0)  # LASHIP eq. 6
        self.pub_u.publish(Float64(data=u))
        self.pub_a.publish(Float64(data=duty_a))
        self.pub_b.publish(Float64(data=duty_b))


def test_my_controller_settles_on_a_laship_step(rig_run) -> None:  # noqa: ANN001
    run = rig_run(
        'laship_step_10mm',
        controller=MyPositionController,
        duration_s=3.0,
        reference={'step_time_s': 0.5, 'final_value': 0.075},
    )  # a 5 mm step at 0.5 s
    run.assert_settles(within_s=1.5, tolerance=5e-4)  # within 1.5 s to within 0.5 mm
    run.assert_overshoot_below(15.0)  # percent of the step
    run.assert_no_chatter(70.0)  # PWM 33 ms: at most ~60 switches/s
    run.assert_pressures_within(min_pa=1.0e5, max_pa=7.1e5)  # absolute, the supply is 7 bar
    assert abs(run.position[-1] - 0.075) < 5e-4  # the arrays are there too
    assert run.metrics['max_abs_error_m'] < 6e-3


@pytest.mark.rig(
    'laship_step_10mm',
    controller=MyPositionController,
    duration_s=2.0,
    controller_parameters={'kp': 600.0},
    reference={'step_time_s': 0.5, 'final_value': 0.075},
)
def test_lower_gain_still_tracks(rig) -> None:  # noqa: ANN001
    rig.assert_tracking_error_below(6e-3, after_s=0.5)
