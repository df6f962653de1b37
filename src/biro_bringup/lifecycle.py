"""Drive a lifecycle (managed) node through its services, as `ros2 lifecycle set` would.

The CAN bridge is a lifecycle node (biro_can_bridge.node): configure opens its buses, activate
makes it publish. `biro launch` starts it with `autostart:=false`, configures it while the other
nodes start, and activates it only once they are ready (`activate_when_ready`), so a replay
loses nothing to slow-starting consumers and no node counts subscribers by hand.

Everything goes through the standard services `<node>/get_state` and `<node>/change_state`
(lifecycle_msgs), so any ROS 2 tool sees the same states.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

# `ros2 lifecycle set` names -> lifecycle_msgs/msg/Transition constants (shutdown: by the current state)
TRANSITIONS = {"configure": "TRANSITION_CONFIGURE", "cleanup": "TRANSITION_CLEANUP",
               "activate": "TRANSITION_ACTIVATE", "deactivate": "TRANSITION_DEACTIVATE",
               "shutdown": "TRANSITION_{STATE}_SHUTDOWN"}
# the primary state each transition ends in when it succeeds
GOAL_STATE = {"configure": "inactive", "cleanup": "unconfigured", "activate": "active", "deactivate": "inactive",
              "shutdown": "finalized"}


class LifecycleError(RuntimeError):
    """A lifecycle service did not answer, or refused a transition (the message names which)."""


def is_driven(spec: Any) -> bool:
    """A graph node (launcher.NodeSpec) whose transitions the launcher drives: `lifecycle: true` in graph.yaml."""
    return bool(getattr(spec, "lifecycle", False))


def node_path(node: Any, name: str, timeout_s: float = 10.0, namespace: str = "") -> str:
    """The fully qualified name of node `name` in `namespace` ('car2' -> '/car2/can_bridge'; '' the
    root), once the ROS graph shows it (waits up to timeout_s). Exact: with two graphs in one domain
    a launcher never drives the other graph's node of the same name."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
    deadline = time.monotonic() + timeout_s
    while True:
        if (name, ns) in set(node.get_node_names_and_namespaces()):
            return f"{ns.rstrip('/')}/{name}"
        if time.monotonic() > deadline:
            raise LifecycleError(f"node {name} is not in the ROS graph under {ns} after {timeout_s:g} s")
        time.sleep(0.05)


class NoAnswer(LifecycleError):
    """A service request that got no answer in its time."""


def _call(node: Any, srv_type: Any, service: str, request: Any, timeout_s: float, executor: Any = None,
          retry: bool = True) -> Any:
    """One service call, spinning `executor` (or a private one for `node`) until the answer. With
    `retry` the request is sent again, with a growing wait, until `timeout_s` (only for requests
    that are harmless to repeat); without, NoAnswer after `timeout_s`."""
    from rclpy.executors import SingleThreadedExecutor

    client = node.create_client(srv_type, service)
    own = executor is None
    deadline = time.monotonic() + timeout_s
    try:
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise (LifecycleError if retry else NoAnswer)(f"{service}: no such service after {timeout_s:g} s")
        if own:
            executor = SingleThreadedExecutor(context=node.context)
            executor.add_node(node)
        # wait_for_service is true once any server of that name is in the graph; a request sent before
        # the node's own server has matched goes nowhere (or to a stale one). So ask again, with a
        # growing wait, until the deadline.
        attempt_s = 1.0 if retry else timeout_s
        while True:
            future = client.call_async(request)
            wait_s = min(attempt_s, max(0.0, deadline - time.monotonic()))
            executor.spin_until_future_complete(future, timeout_sec=wait_s)
            if future.done():
                return future.result()
            client.remove_pending_request(future)
            if not retry or time.monotonic() >= deadline:
                raise NoAnswer(f"{service}: no answer within {timeout_s:g} s")
            attempt_s *= 2.0
    finally:
        if own and executor is not None:
            executor.remove_node(node)
            executor.shutdown(timeout_sec=0.5)
        node.destroy_client(client)


def get_state(node: Any, target: str, timeout_s: float = 5.0, executor: Any = None) -> str:
    """The primary state label of `target` (a fully qualified node name): unconfigured, inactive, active..."""
    from lifecycle_msgs.srv import GetState

    return _call(node, GetState, f"{target}/get_state", GetState.Request(), timeout_s, executor).current_state.label


def change_state(node: Any, target: str, transition: str, timeout_s: float = 10.0, executor: Any = None) -> None:
    """Ask `target` for a transition (configure, activate, deactivate, cleanup, shutdown); raise
    LifecycleError if it refuses (its callback failed, or the transition is not valid from its state)."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    if transition not in TRANSITIONS:
        raise ValueError(f"unknown lifecycle transition {transition!r}; one of {list(TRANSITIONS)}")
    constant = TRANSITIONS[transition]
    if "{STATE}" in constant:  # shutdown has one transition per primary state
        constant = constant.format(STATE=get_state(node, target, timeout_s, executor).upper())
    request = ChangeState.Request()
    request.transition.id = getattr(Transition, constant)
    # A transition is not harmless to repeat: rclpy's lifecycle node raises in its service callback on
    # a transition its state no longer has (configure when already inactive) and never answers. So
    # when an answer does not come, look at the state first: reached is done (the answer was lost or
    # slow), else ask again, with a growing wait, until the deadline.
    deadline = time.monotonic() + timeout_s
    attempt_s = 1.0
    while True:
        wait_s = max(0.1, min(attempt_s, deadline - time.monotonic()))
        try:
            response = _call(node, ChangeState, f"{target}/change_state", request, wait_s, executor, retry=False)
        except NoAnswer:
            if get_state(node, target, max(1.0, deadline - time.monotonic()), executor) == GOAL_STATE[transition]:
                return
            if time.monotonic() >= deadline:
                raise LifecycleError(f"{target}/change_state: no answer within {timeout_s:g} s") from None
            attempt_s *= 2.0
            continue
        if response.success or get_state(node, target, timeout_s, executor) == GOAL_STATE[transition]:
            return
        raise LifecycleError(f"{target}: transition '{transition}' refused")


def activate_when_ready(node: Any, name: str, wait_ready: Callable[[], Any] | None = None, *,
                        namespace: str = "", timeout_s: float = 30.0, report: Callable[[str], None] = print,
                        executor: Any = None) -> str:
    """Bring lifecycle node `name` to active: configure it (if unconfigured), call `wait_ready()` (the
    launcher's wait for the consumers; the buses are already open meanwhile), then activate.
    Returns the node's fully qualified name; raises LifecycleError naming the failing step."""
    t0 = time.monotonic()
    target = node_path(node, name, timeout_s, namespace)
    if get_state(node, target, timeout_s, executor) == "unconfigured":
        change_state(node, target, "configure", timeout_s, executor)
        report(f"{name} configured (buses open) after {time.monotonic() - t0:.1f} s")
    if wait_ready is not None:
        wait_ready()
    change_state(node, target, "activate", timeout_s, executor)
    report(f"{name} active after {time.monotonic() - t0:.1f} s")
    return target
