"""seeme_lifecycle_node: the managed (rclpy.lifecycle) variant of seeme_node.

configure loads the checkpoint and creates the stream, worker, publishers and subscriptions (a failed load returns
FAILURE: the node stays up, unconfigured, and says why in its log and on /diagnostics); activate starts processing
and publishing; deactivate stops both and drops the window; cleanup releases the model. Same parameters and topics
as seeme_node (``seeme_ros.ros.node``).
"""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from seeme_ros.ros.node import SeemeCore, run

NODE_NAME = "seeme_lifecycle_node"


class SeemeLifecycleNode(LifecycleNode):
    NAME = NODE_NAME

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.core = SeemeCore(self, lifecycle=True)  # publishes /diagnostics in every state

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.core.bad_parameters or not self.core.configure():
            return TransitionCallbackReturn.FAILURE
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        ret = super().on_activate(state)  # activates the lifecycle publishers
        self.core.set_active(True)
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.set_active(False)
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.cleanup()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.cleanup()
        return super().on_shutdown(state)

    def shutdown(self) -> None:
        self.core.cleanup()


def main(args=None) -> None:
    run(SeemeLifecycleNode, args)


if __name__ == "__main__":
    main()
