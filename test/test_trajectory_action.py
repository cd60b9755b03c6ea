# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The shaper node's FollowJointTrajectory proxy, with a real action client and control_msgs.

A client (as MoveIt's) sends goals to the proxy; behind it a scripted
controller keeps what it is sent, or the plant node's simulated controller
executes it.  The shaped goal is checked point by point against the exact
convolution of the controller's interpolation (test/trajectory_reference.py).
"""
from __future__ import annotations

import math

from action_msgs.msg import GoalStatus
from action_util import (arrays, client_for, FJT, goal_of, NAMES, outcome, P1,
                         ScriptedController, send, SKIP_REASON, T1, tolerance, unique, V1)
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rostest_util import Collector, reliable_qos, start_executable, stop_process
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from trajectory_reference import curves_of, shaped
from zshaper_ros.core.design import design
from zshaper_ros.core.params import FOLLOW_JOINT_TRAJECTORY_TYPE as TYPE
from zshaper_ros.core.trajectory import jtc_curve, make_trajectory, to_ns
from zshaper_ros.ros.plant_node import PlantNode
from zshaper_ros.ros.shaper_node import ShaperNode

if FJT is None:
    pytest.skip(SKIP_REASON, allow_module_level=True)

#: the node's default design: 2-hump EI (V = 5 %) for 4 Hz
H = design('ei', 2 * math.pi * 4.0, humps=2, vtol=0.05)


_STARTED = []


@pytest.fixture(autouse=True)
def _cleanup(ros):
    """Every node and scripted controller a test started goes away after it."""
    yield
    while _STARTED:
        thing = _STARTED.pop()
        if isinstance(thing, ScriptedController):
            thing.server.destroy()
        else:
            ros.remove(thing)


def scripted(ros, name, **kw):
    ctrl = ScriptedController(ros, name, **kw)
    _STARTED.append(ctrl)
    return ctrl


def proxy(ros, params=None, output=None):
    """Start a shaper node proxying ``input`` -> ``output``; return (node, input, output)."""
    inp, out = unique('shaped'), output or unique('controller')
    overrides = [Parameter('message_type', value=TYPE),
                 Parameter('diagnostics_period', value=0.05)]
    overrides += [Parameter(k, value=v) for k, v in (params or {}).items()]
    node = ros.add(ShaperNode(node_name=unique('zshaper')[1:], context=ros.context,
                              parameter_overrides=overrides,
                              cli_args=['--ros-args', '-r', f'input:={inp}',
                                        '-r', f'output:={out}']))
    _STARTED.append(node)
    return node, inp, out


def plant(ros, params=None):
    """Start a simulated controller serving ``command``; return (node, its action name)."""
    ns = unique('arm')
    overrides = [Parameter('message_type', value=TYPE)]
    overrides += [Parameter(k, value=v) for k, v in (params or {}).items()]
    node = ros.add(PlantNode(namespace=ns, context=ros.context, parameter_overrides=overrides))
    _STARTED.append(node)
    return node, f'{ns}/command'


def check_shaped(traj_msg, t, P, V, shaper=H):
    """Check that the controller's goal is the exact convolution of (t, P, V) interpolated."""
    T, Ps, Vs, As = arrays(traj_msg)
    assert list(traj_msg.joint_names) == list(NAMES)
    assert T[0] == 0.0 and T[-1] == pytest.approx(t[-1] + shaper.duration, abs=1e-9)
    curves = curves_of(t, P, V)
    for j, c in enumerate(curves):
        for d, got in enumerate((Ps, Vs, As)):
            ref = np.array([shaped(c, shaper, x, d) for x in T])
            np.testing.assert_allclose(got[:-1, j], ref[:-1], rtol=1e-8, atol=1e-8)
        assert Ps[-1, j] == P[-1, j] and Vs[-1, j] == 0.0


def test_a_goal_is_shaped_forwarded_and_its_feedback_and_result_relayed(ros):
    node, inp, out = proxy(ros)
    assert np.allclose(node.plan.shaper.amplitudes, H.amplitudes)
    fb = FJT.Feedback()
    fb.joint_names = list(NAMES)
    fb.desired.positions = [0.25, 0.5]
    fb.error.positions = [1e-3, -2e-3]
    ctrl = scripted(ros, out, feedback=[fb, fb],
                    result=('abort', FJT.Result.GOAL_TOLERANCE_VIOLATED, 'wobbly'))
    client = client_for(ros, inp)
    got = []
    handle = send(ros, client, goal_of(T1, P1, V1), feedback=got.append)
    assert handle.accepted
    status, code, text = outcome(ros, handle)
    # the result goes back unchanged, with the controller's status
    assert (status, code, text) == (GoalStatus.STATUS_ABORTED,
                                    FJT.Result.GOAL_TOLERANCE_VIOLATED, 'wobbly')
    ros.spin_until(lambda: len(got) == 2, 5.0, 'the relayed feedback')
    assert list(got[0].feedback.desired.positions) == [0.25, 0.5]
    assert list(got[1].feedback.error.positions) == [1e-3, -2e-3]
    assert len(ctrl.received) == 1
    check_shaped(ctrl.received[0].trajectory, T1, P1, V1)
    s = node.streams[0]
    assert s.received == 1 and s.published == 1 and s.rejected == 0
    assert s.feedback_relayed == 2


def test_the_tolerances_go_through_unchanged(ros):
    node, inp, out = proxy(ros)
    ctrl = scripted(ros, out)
    client = client_for(ros, inp)
    path = [tolerance('elbow', 0.1, 0.5, -1.0)]
    goal = [tolerance('shoulder', 0.01, 0.02), tolerance('elbow', 0.03)]
    g = goal_of(T1, P1, V1, path=path, goal=goal, goal_time=0.75)
    g.component_path_tolerance = []
    status = outcome(ros, send(ros, client, g))[0]
    assert status == GoalStatus.STATUS_SUCCEEDED
    fwd = ctrl.received[0]
    assert fwd.path_tolerance == path and fwd.goal_tolerance == goal
    assert (fwd.goal_time_tolerance.sec, fwd.goal_time_tolerance.nanosec) == (0, 750_000_000)


BAD = {
    'no_joints': ({'names': ()}, 'no joint names'),
    'nan': ({'P': np.array([[0.0, 1.0], [math.nan, 0.8], [0.7, 0.3], [1.0, 0.0]])},
            'must be finite'),
    'unknown_joint': ({'names': ('shoulder', 'wrist')}, 'do not match the expected joints'),
    'not_increasing': ({'t': np.array([0.0, 0.6, 0.6, 1.0])}, 'not strictly increasing'),
    'moving_end': ({'V': np.array([[0.0, 0.0], [1.2, -1.0], [1.0, -1.3], [0.0, 0.2]])},
                   'is not zero'),
    'no_points': ({'t': np.zeros(0), 'P': np.zeros((0, 2)), 'V': None}, 'no points'),
    'sizes': ({'P': [[0.0, 1.0], [0.2], [0.7, 0.3], [1.0, 0.0]], 'V': None},
              '1 positions for 2 joint names'),
    'path_tolerance_joint': ({'path': [tolerance('knee', 0.1)]}, "joint 'knee'"),
    'illegal_tolerance': ({'goal': [tolerance('elbow', -0.5)]}, 'illegal tolerance'),
    'negative_goal_time': ({'goal_time': -1.0}, 'goal_time_tolerance must be >= 0'),
    'ended_in_the_past': ({'stamp_ns': 1_000_000_000}, 'in the past'),
}


def test_every_kind_of_invalid_goal_is_rejected_with_its_reason_and_nothing_forwarded(ros):
    node, inp, out = proxy(ros, {'trajectory_joints': list(NAMES)})
    ctrl = scripted(ros, out)
    client = client_for(ros, inp)
    diags = Collector(ros, DiagnosticArray, '/diagnostics')
    s = node.streams[0]
    for k, (name, (change, reason)) in enumerate(sorted(BAD.items())):
        args = {'t': T1, 'P': P1, 'V': V1, 'names': NAMES}
        args.update(change)
        handle = send(ros, client, goal_of(args.pop('t'), args.pop('P'), args.pop('V'),
                                           **args))
        assert not handle.accepted, name
        assert s.rejected == k + 1 and reason in s.last_reason, (name, s.last_reason)
    # effort and a multi-DOF trajectory, which it does not shape
    g = goal_of(T1, P1, V1)
    g.trajectory.points[1].effort = [1.0, 2.0]
    assert not send(ros, client, g).accepted and 'effort' in s.last_reason
    g = goal_of(T1, P1, V1)
    g.multi_dof_trajectory.joint_names = ['base']
    assert not send(ros, client, g).accepted and 'multi_dof' in s.last_reason
    ros.spin_for(0.2)
    assert ctrl.received == [] and s.published == 0 and s.received == 0
    # kept in /diagnostics
    mine = f'{node.get_name()}: stream default'
    ros.spin_until(lambda: any(st.name == mine and 'rejected' in st.message
                               and 'multi_dof' in st.message
                               for m in diags.messages for st in m.status), 10.0,
                   'the rejection in /diagnostics')
    # and the next good goal goes through
    assert outcome(ros, send(ros, client, goal_of(T1, P1, V1)))[0] == \
        GoalStatus.STATUS_SUCCEEDED
    assert len(ctrl.received) == 1


def test_a_controller_that_rejects_aborts_the_goal_with_the_reason(ros):
    node, inp, out = proxy(ros)
    scripted(ros, out, accept=False)
    client = client_for(ros, inp)
    status, code, text = outcome(ros, send(ros, client, goal_of(T1, P1, V1)))
    assert status == GoalStatus.STATUS_ABORTED and code == FJT.Result.INVALID_GOAL
    assert 'rejected the goal' in text and out in text
    # the shaper forgets the goal that never ran: the next one starts afresh
    assert node.streams[0].core.executing_until_ns is None


@pytest.mark.slow        # waits out real time
def test_an_absent_controller_aborts_the_goal_after_the_timeout_and_blocks_nothing(ros):
    node, inp, out = proxy(ros, {'action_timeout': 1.5, 'streams': ['arm', 'gripper'],
                                 'arm.message_type': TYPE, 'arm.input': 'arm_in',
                                 'arm.output': 'arm_out',
                                 'gripper.message_type': 'std_msgs/msg/Float64',
                                 'gripper.input': 'gripper_in', 'gripper.output': 'gripper_out'})
    ns = node.get_namespace().rstrip('/')
    client = client_for(ros, f'{ns}/arm_in')
    handle = send(ros, client, goal_of(T1, P1, V1))
    assert handle.accepted
    # meanwhile the other stream shapes and the node answers its services
    pub = ros.node.create_publisher(Float64, f'{ns}/gripper_in', reliable_qos())
    outs = Collector(ros, Float64, f'{ns}/gripper_out')
    ros.wait_for_subscribers(pub)
    pub.publish(Float64(data=0.5))
    describe = ros.node.create_client(Trigger, f'{ns}/{node.get_name()}/describe')
    assert ros.call(describe, Trigger.Request()).success
    ros.spin_until(lambda: len(outs) > 10, 5.0, 'the other stream')
    fut = handle.get_result_async()
    assert not fut.done()
    status, code, text = outcome(ros, handle)
    assert status == GoalStatus.STATUS_ABORTED and code == FJT.Result.INVALID_GOAL
    assert 'no controller serving' in text and '1.5 s' in text
    assert node.streams[0].controller_failures == 1


def test_a_cancel_is_forwarded_and_the_goal_ends_canceled(ros):
    node, inp, out = proxy(ros)
    ctrl = scripted(ros, out, hold=True)
    client = client_for(ros, inp)
    handle = send(ros, client, goal_of(T1, P1, V1))
    s = node.streams[0]
    ros.spin_until(lambda: ctrl._waiting and s._active is not None
                   and s._active.downstream is not None, 10.0, 'the goal at the controller')
    fut = handle.cancel_goal_async()
    ros.spin_until(fut.done, 10.0, 'the cancel response')
    assert len(fut.result().goals_canceling) == 1
    status, code, text = outcome(ros, handle)
    assert status == GoalStatus.STATUS_CANCELED and text == 'cancelled here'
    assert ctrl.cancels == 1
    # a cancel for a goal that has ended: refused by the action server, nothing changes
    fut = handle.cancel_goal_async()
    ros.spin_until(fut.done, 10.0, 'the second cancel response')
    assert fut.result().return_code != 0 and ctrl.cancels == 1
    assert node.streams[0].core.executing_until_ns is None     # the controller holds


def test_a_new_goal_preempts_the_old_one_which_ends_as_jtc_ends_it_without_a_jump(ros):
    node, inp, out = proxy(ros)
    ctrl = scripted(ros, out, hold=True)
    client = client_for(ros, inp)
    # stamped goals: the proxy and the controller agree on the time axis exactly
    now = node.get_clock().now().nanoseconds
    s1 = now + 500_000_000
    first = send(ros, client, goal_of(T1, P1, V1, stamp_ns=s1))
    ros.spin_until(lambda: len(ctrl.received) == 1, 10.0, 'the first goal forwarded')
    s2 = s1 + 400_000_000
    T2 = np.array([0.0, 0.5, 0.9])
    curve = jtc_curve(make_trajectory(NAMES, to_ns(T1), P1, V1))
    p0, v0, a0 = (x[0] for x in curve.evaluate([0.4], left=True))
    P2 = np.array([p0, [0.3, 0.5], [0.1, 0.9]])
    V2 = np.array([v0, [-0.5, 0.5], [0.0, 0.0]])
    A2 = np.array([a0, [0.0, 0.0], [0.0, 0.0]])    # the planner starts from the state
    second = send(ros, client, goal_of(T2, P2, V2, A2, stamp_ns=s2))
    assert second.accepted
    status, code, text = outcome(ros, first)
    assert (status, code) == (GoalStatus.STATUS_ABORTED, FJT.Result.INVALID_GOAL)
    assert 'preempted' in text
    ros.spin_until(lambda: len(ctrl.received) == 2, 10.0, 'the second goal forwarded')
    old, new = ctrl.received[0].trajectory, ctrl.received[1].trajectory
    assert old.header.stamp.sec * 10 ** 9 + old.header.stamp.nanosec == s1
    assert new.header.stamp.sec * 10 ** 9 + new.header.stamp.nanosec == s2
    # where the controller switches, the new shaped trajectory starts where
    # the old shaped one is: no jump in position, velocity or acceleration
    t_old, P_old, V_old, A_old = arrays(old)
    shaped_old = jtc_curve(make_trajectory(NAMES, to_ns(t_old), P_old, V_old, A_old))
    state = [x[0] for x in shaped_old.evaluate([0.4], left=True)]
    t_new, P_new, V_new, A_new = arrays(new)
    assert t_new[0] == 0.0
    for d, (want, got) in enumerate(zip(state, (P_new[0], V_new[0], A_new[0]))):
        np.testing.assert_allclose(got, want, atol=1e-6 * 10 ** d, err_msg=f'd={d}')
    assert node.streams[0].preempted == 1 and node.streams[0].replaced == 1
    ctrl.release()
    assert outcome(ros, second)[0] == GoalStatus.STATUS_SUCCEEDED


@pytest.mark.slow
def test_end_to_end_through_the_simulated_controller(ros):
    # on its own clock: exact periods, so the undamped payload settles as
    # the shaper promises whatever the machine's load (in real time a late
    # period is one longer step, which excites it)
    ctrl_node, action = plant(ros, {'simulate_clock': True})
    node, inp, _ = proxy(ros, output=action)
    client = client_for(ros, inp)
    got = []
    handle = send(ros, client, goal_of(T1, P1, V1), feedback=got.append)
    status, code, text = outcome(ros, handle)
    assert (status, code) == (GoalStatus.STATUS_SUCCEEDED, FJT.Result.SUCCESSFUL)
    assert text == 'Goal successfully reached!'
    assert got and list(got[-1].feedback.joint_names) == list(NAMES)
    assert node.streams[0].results == {'SUCCEEDED': 1}


def test_a_long_added_time_warns_once_per_design_naming_moveits_settings(ros):
    node, inp, out = proxy(ros, {'omega_n': 2 * math.pi * 0.5})      # 3 s of shaping
    scripted(ros, out)
    client = client_for(ros, inp)
    warned = []
    logger = node.streams[0].node.get_logger()
    original = logger.warning

    def spy(msg, **kw):
        warned.append(msg)
        return original(msg, **kw)
    logger.warning = spy
    try:
        for _ in range(2):
            outcome(ros, send(ros, client, goal_of(T1, P1, V1)), timeout=30.0)
    finally:
        logger.warning = original
    moveit = [w for w in warned if 'allowed_goal_duration_margin' in w]
    assert len(moveit) == 1 and 'allowed_execution_duration_scaling' in moveit[0]
    assert node.streams[0].last_added_s == pytest.approx(3.0, abs=1e-6)


@pytest.mark.slow
def test_the_executables_run_as_the_moveit_configuration_names_them(ros):
    """Run both executables: the proxy remapped as documented, the controller's action served."""
    ctrl = start_executable('plant_node', ros_args=[
        '-p', f'message_type:={TYPE}', '-p', 'simulate_clock:=true',
        '-r', 'command:=/arm_controller/follow_joint_trajectory',
        '-r', '__node:=arm_controller_sim'])
    shaper = start_executable('shaper_node', ros_args=[
        '-p', f'message_type:={TYPE}', '-r', 'input:=/arm_shaped/follow_joint_trajectory',
        '-r', 'output:=/arm_controller/follow_joint_trajectory'])
    try:
        client = client_for(ros, '/arm_shaped/follow_joint_trajectory', timeout=60.0)
        handle = send(ros, client, goal_of(T1, P1, V1), timeout=30.0)
        assert handle.accepted
        status, code, text = outcome(ros, handle, timeout=60.0)
        assert (status, code, text) == (GoalStatus.STATUS_SUCCEEDED, FJT.Result.SUCCESSFUL,
                                        'Goal successfully reached!')
    finally:
        results = [stop_process(p) for p in (shaper, ctrl)]
    for code, _, err in results:
        assert code == 0, err


def test_a_cancel_while_waiting_for_the_controller_ends_the_goal_with_nothing_forwarded(ros):
    node, inp, out = proxy(ros, {'action_timeout': 30.0})
    client = client_for(ros, inp)
    handle = send(ros, client, goal_of(T1, P1, V1))
    assert handle.accepted
    fut = handle.cancel_goal_async()
    ros.spin_until(fut.done, 10.0, 'the cancel response')
    status, _, text = outcome(ros, handle, timeout=10.0)
    assert status == GoalStatus.STATUS_CANCELED and 'before it was forwarded' in text
    s = node.streams[0]
    assert s.published == 0 and s.core.executing_until_ns is None


@pytest.mark.slow
def test_preemption_through_the_simulated_controller(ros):
    # both on the controller's clock: the proxy knows the first still executes
    ctrl_node, action = plant(ros, {'simulate_clock': True})
    node, inp, _ = proxy(ros, {'use_sim_time': True}, output=action)
    client = client_for(ros, inp)
    T = np.array([0.0, 1.5])
    first = send(ros, client, goal_of(T, [[0.0, 0.0], [1.0, 1.0]], [[0, 0], [0, 0]]))
    c = ctrl_node.controller
    ros.spin_until(lambda: c.active is not None and c.sim.now_ns * 1e-9 > c.last_start_s + 0.5,
                   30.0, 'the first goal half way')
    second = send(ros, client, goal_of(np.array([0.0, 0.8]), [[0.4, 0.4], [0.2, 0.1]],
                                       [[0, 0], [0, 0]]))
    status, code, text = outcome(ros, first)
    assert (status, code) == (GoalStatus.STATUS_ABORTED, FJT.Result.INVALID_GOAL)
    assert 'preempted' in text
    status, code, _ = outcome(ros, second, timeout=60.0)
    assert (status, code) == (GoalStatus.STATUS_SUCCEEDED, FJT.Result.SUCCESSFUL)
    assert node.streams[0].replaced == 1
    assert c.results == {'INVALID_GOAL': 1, 'SUCCESSFUL': 1}
