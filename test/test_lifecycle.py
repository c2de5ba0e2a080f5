"""seeme_lifecycle_node transitions: configure loads, activate publishes, deactivate stops, cleanup releases; a
checkpoint that fails to load fails configure and leaves the node up, unconfigured."""

from __future__ import annotations

from lifecycle_msgs.msg import State
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from test_node import Harness, ckpt, node_params, ros, stamps_of  # noqa: F401 - fixtures

from seeme_ros.ros.lifecycle_node import SeemeLifecycleNode


def test_transitions(ros, ckpt):  # noqa: F811
    node = SeemeLifecycleNode(parameter_overrides=node_params(ckpt, stride=4))
    h = Harness(node)
    try:
        assert not node.core.configured and node.core.estimator is None
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.core.configured and node.core.estimator is not None and not node.core.active
        h.wait_connected()
        h.stream_frames(20)  # configured but inactive: nothing is processed or published
        h.spin_for(0.3)
        assert h.estimates == [] and node.core.stream.counters.frames == 0
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        h.spin_for(0.3)
        sent = h.stream_frames(20)
        assert h.spin_until(lambda: len(h.estimates) >= 20)
        assert stamps_of(h.estimates) == sent
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        n = len(h.estimates)
        h.stream_frames(20)
        h.spin_for(0.5)
        assert len(h.estimates) == n
        res = node.set_parameters([Parameter("num_inference_steps", value=3)])[0]
        assert res.successful
        assert not node.set_parameters([Parameter("stride", value=2)])[0].successful  # configured: start-up only
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert node.core.estimator is None and node.core.stream is None and not node.core.configured
        assert node.set_parameters([Parameter("stride", value=2)])[0].successful  # unconfigured: allowed
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS and node.core.stream.cfg.stride == 2
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        h.spin_for(0.3)
        sent = h.stream_frames(20, start=100)
        assert h.spin_until(lambda: stamps_of(h.estimates)[-1] >= sent[-2])
    finally:
        h.close()


def test_failed_configure_stays_unconfigured(ros, ckpt, tmp_path):  # noqa: F811
    missing = tmp_path / "empty_ckpt"
    missing.mkdir()
    node = SeemeLifecycleNode(parameter_overrides=[Parameter("checkpoint", value=str(missing))])
    h = Harness(node)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert node._state_machine.current_state[0] == State.PRIMARY_STATE_UNCONFIGURED
        assert "checkpoint file missing" in node.core.config_error
        assert h.spin_until(lambda: any(s.level == s.ERROR and "not configured" in s.message
                                        for d in h.diags for s in d.status), 3.0)  # fmt: skip
        node.set_parameters([Parameter("checkpoint", value=str(ckpt))])
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS  # fixed: now it loads
    finally:
        h.close()
