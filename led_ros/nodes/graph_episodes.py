"""Episodes through the node graph: a lockstep client of the sim's services and topics.

``EpisodeClient`` runs one episode of a network controller on a sim node (``led_ros.nodes.sim``,
in this process or another), exactly as any ROS controller would:

1. if the sim's ``task``, ``trial_seed``, ``trial_index`` or ``trial_steps`` parameters are not
   the episode's, it sets them through the sim's standard parameter service
   (``<sim>/set_parameters_atomically``);
2. it calls the sim's ``reset`` service, which answers with the episode's ``start_stamp``;
3. it answers each ``ir`` observation of that episode once with a ``cmd_vel`` command from the
   network (lockstep: every command is one step);
4. the episode is over when the sim publishes its ``episode/result`` (same ``start_stamp``).

Observations of other episodes (older stamps, the sim's autostarted episode) are never answered,
and the step-0 observation, which the sim publishes before its reset response is sent, is kept until
that response says which episode it belongs to.  Every wait (the service, its answer, the next
observation) is bounded by ``timeout``; a sim that stops answering raises ``SimUnavailable``.

The client waits in one of two ways:

* with ``executor`` given, it drives that executor itself, ``spin_once`` until the awaited thing is
  done (a test, or any single-threaded program whose sim and client share that executor);
* without it, another thread spins the node (the learner node's executor) and the client, called
  from a worker thread, sleeps on a condition that the callbacks notify.

Either way the completion test is a plain flag checked after every callback, not
``spin_until_future_complete``, whose per-call set-up costs 5-30 ms against ~0.4 ms for a service
round trip in one process.

``GraphEngine`` wraps a task's fast engine so that its fitness evaluations (``evaluate``,
``evaluate_with_steps``) run every (sample, trial) episode through the graph, while everything
else (demonstration learning) stays in the fast engine.  The sim names a trial by one int64 set
seed and an index, so ``graph_task`` also maps the training's trial sets, which are keyed by tuples
such as (seed, purpose, iteration), onto sim sets (``graph_trial_seed``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from geometry_msgs.msg import Twist
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String
from std_srvs.srv import Trigger

from led_ros.core.network import NetworkShape
from led_ros.engines.pymunk_common import NetworkPolicy
from led_ros.nodes import messages as m

__all__ = ["EpisodeClient", "EpisodeResult", "GraphEngine", "SimUnavailable", "graph_task", "graph_trial_seed",
           "sim_trial"]


class SimUnavailable(RuntimeError):
    """The sim did not answer in time (its service, a reset, or the next lockstep observation)."""


@dataclass(frozen=True)
class EpisodeResult:
    """One episode as the sim reported it, and how long it took on the wall clock."""

    fitness: float
    steps: int
    reason: str
    trial_seed: int
    trial: int
    start_ns: int
    seconds: float

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.seconds if self.seconds > 0 else math.inf


class _Episode:
    """The state of the episode being run (shared between the callbacks and the caller)."""

    def __init__(self, policy: NetworkPolicy, vmax: float, axle: float, n_inputs: int) -> None:
        self.policy, self.vmax, self.axle, self.n_inputs = policy, vmax, axle, n_inputs
        self.start_ns: int | None = None  # known once the reset response arrived
        self.answered = -1  # stamp (ns) of the last observation answered
        self.steps = 0  # observations answered
        self.result: dict | None = None
        self.last_progress = time.monotonic()


class EpisodeClient:
    """Runs lockstep episodes of a network on the sim whose services and topics ``node`` sees.

    ``node``: the node that owns the client's entities (a ``cmd_vel`` publisher, ``ir`` and
    ``episode/result`` subscriptions, the ``reset`` and parameter service clients), under the
    relative names of ``msg_docs/topics.md``, so the node's namespace picks the graph.
    ``sim_node``: the sim's node name (relative, resolved in that namespace) for its parameter
    service.  ``executor``: see the module docstring.  ``timeout``: s of wall time for every wait.
    ``callback_group``: for the entities, when a multi-threaded executor spins ``node``.
    """

    def __init__(self, node: Node, *, sim_node: str = "sim", executor: Any = None, timeout: float = 10.0,
                 callback_group: Any = None) -> None:
        if not timeout > 0:
            raise ValueError(f"timeout must be > 0 s, got {timeout}")
        self.node = node
        self.executor = executor
        self.timeout = float(timeout)
        self._cv = threading.Condition()
        self._episode: _Episode | None = None
        self._early: LaserScan | None = None  # an observation that came before the reset response
        self._sim_parameters: dict[str, Any] | None = None  # what the sim was last seen to run
        group = {"callback_group": callback_group}
        self._cmd_pub = node.create_publisher(Twist, m.TOPIC_CMD_VEL, m.QOS_STREAM,
                                              event_callbacks=m.fast_publisher_events(), **group)
        self._ir_sub = node.create_subscription(LaserScan, m.TOPIC_IR, self._ir_callback, m.QOS_STREAM,
                                                event_callbacks=m.fast_subscription_events(), **group)
        self._result_sub = node.create_subscription(String, m.TOPIC_RESULT, self._result_callback, m.QOS_STREAM,
                                                    **group)
        self._reset = node.create_client(Trigger, m.SERVICE_RESET, **group)
        self._set_parameters = node.create_client(SetParametersAtomically, f"{sim_node}/set_parameters_atomically",
                                                  **group)

    def destroy(self) -> None:
        for entity, destroy in ((self._cmd_pub, self.node.destroy_publisher),
                                (self._ir_sub, self.node.destroy_subscription),
                                (self._result_sub, self.node.destroy_subscription),
                                (self._reset, self.node.destroy_client),
                                (self._set_parameters, self.node.destroy_client)):
            destroy(entity)

    # --- waiting ----------------------------------------------------------------------------------

    def _wait(self, done: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``done()`` (checked after every callback), at most ``timeout`` s; its value."""
        deadline = time.monotonic() + timeout
        if self.executor is not None:
            while not done():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.executor.spin_once(timeout_sec=min(left, 0.05))
            return True
        with self._cv:
            while not done():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(min(left, 0.05))
            return True

    def _notify(self) -> None:
        with self._cv:
            self._cv.notify_all()

    def _call(self, client, request, what: str):
        """A service call, bounded by the timeout; SimUnavailable if it is not answered."""
        if not self._wait(client.service_is_ready, self.timeout):
            raise SimUnavailable(f"the sim's {client.srv_name} service is not available ({self.timeout:g} s)")
        future = client.call_async(request)
        future.add_done_callback(lambda _f: self._notify())
        if not self._wait(future.done, self.timeout):
            client.remove_pending_request(future)
            raise SimUnavailable(f"the sim did not answer {what} within {self.timeout:g} s")
        return future.result()

    def wait_for_sim(self, timeout: float | None = None) -> bool:
        """Wait until the sim's reset service is up and its ``ir`` and ``cmd_vel`` endpoints are matched."""
        node = self.node

        def ready() -> bool:
            return (self._reset.service_is_ready() and self._ir_sub.get_publisher_count() >= 1
                    and self._cmd_pub.get_subscription_count() >= 1
                    and node.count_publishers(self._result_sub.topic_name) >= 1)

        return self._wait(ready, self.timeout if timeout is None else timeout)

    # --- callbacks ----------------------------------------------------------------------------

    def _ir_callback(self, msg: LaserScan) -> None:
        episode = self._episode
        if episode is None:
            return
        if episode.start_ns is None:
            with self._cv:
                if episode.start_ns is None:  # the step-0 observation, before the reset response
                    self._early = msg
                    return
        self._answer(episode, msg)

    def _answer(self, episode: _Episode, msg: LaserScan) -> None:
        stamp = m.ns_from_time(msg.header.stamp)
        with self._cv:
            if stamp < episode.start_ns or stamp <= episode.answered or episode.result is not None:
                return  # another episode's, or a resend of one already answered
            try:
                ir = m.ir_from_scan(msg, episode.n_inputs)
            except m.MalformedMessage as exc:
                self.node.get_logger().warn(f"dropped ir: {exc}", throttle_duration_sec=2.0)
                return
            # Until cmd_vel has a subscriber a command would be lost: the stamp then stays
            # unanswered, and the sim's resend of it gets the answer.
            if self._cmd_pub.get_subscription_count() == 0:
                return
            v_left, v_right = episode.policy.wheel_speeds(ir, episode.vmax)
            episode.answered = stamp
            episode.steps += 1
            episode.last_progress = time.monotonic()
        v, w = m.wheels_to_twist(v_left, v_right, episode.axle)
        self._cmd_pub.publish(m.twist_msg(v, w))

    def _result_callback(self, msg: String) -> None:
        episode = self._episode
        if episode is None or episode.start_ns is None:
            return
        try:
            result = json.loads(msg.data)
            start = int(result["start_stamp"]["sec"]) * 1_000_000_000 + int(result["start_stamp"]["nanosec"])
        except (ValueError, KeyError, TypeError):
            return
        if start == episode.start_ns:
            with self._cv:
                episode.result = result
                self._cv.notify_all()

    # --- episodes -----------------------------------------------------------------------------

    def _ensure_parameters(self, wanted: dict[str, Any]) -> None:
        if self._sim_parameters == wanted:
            return
        request = SetParametersAtomically.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg() for name, value in wanted.items()])
        response = self._call(self._set_parameters, request, "set_parameters_atomically")
        if not response.result.successful:
            raise SimUnavailable(f"the sim refused the episode's parameters {wanted}: {response.result.reason}")
        self._sim_parameters = dict(wanted)

    def run(self, params: np.ndarray, shape: NetworkShape, world: Any, trial_seed: int, trial_index: int,
            task: str = "exploration") -> EpisodeResult:
        """One lockstep episode of the network ``params`` (``shape``) on trial ``trial_index`` of the sim's
        set (``trial_seed``,), ``world.trial_steps`` steps; the sim's result.

        ``world`` gives the episode's length and the wheel rule (``max_wheel_speed``, ``axle``): it
        must be the world the sim runs.  Raises SimUnavailable if the sim stops answering for
        ``timeout`` s, RuntimeError if the episode is ended by someone else.
        """
        wanted = {"task": task, "trial_seed": int(trial_seed), "trial_index": int(trial_index),
                  "trial_steps": int(world.trial_steps)}
        policy = NetworkPolicy(shape, params)
        started = time.perf_counter()
        for _attempt in range(2):
            self._ensure_parameters(wanted)
            episode = _Episode(policy, float(world.max_wheel_speed), float(world.axle), shape.n_inputs)
            self._early = None
            self._episode = episode
            response = self._call(self._reset, Trigger.Request(), "reset")
            if not response.success:
                self._episode = None
                raise SimUnavailable(f"the sim's reset failed: {response.message}")
            state = json.loads(response.message)
            seen = {"task": state["task"], "trial_seed": state["trial_seed"], "trial_index": state["trial"],
                    "trial_steps": state["trial_steps"]}
            if seen == wanted:
                break
            # Someone changed the sim's parameters since they were set: set them again.
            self._episode, self._sim_parameters = None, seen
        else:
            raise SimUnavailable(f"the sim runs {seen} instead of {wanted}")
        start_ns = int(state["start_stamp"]["sec"]) * 1_000_000_000 + int(state["start_stamp"]["nanosec"])
        with self._cv:
            episode.start_ns = start_ns
            episode.last_progress = time.monotonic()
            early, self._early = self._early, None
        if early is not None:
            self._answer(episode, early)

        def stalled() -> bool:
            return time.monotonic() - episode.last_progress > self.timeout

        try:
            while episode.result is None:
                self._wait(lambda: episode.result is not None or stalled(), self.timeout)
                if episode.result is None and stalled():
                    raise SimUnavailable(
                        f"no observation from the sim for {self.timeout:g} s (step {episode.steps} of "
                        f"{world.trial_steps} of trial {trial_index} of set ({trial_seed},))")
        finally:
            self._episode = None
        result = episode.result
        if result["reason"] not in ("truncated", "terminated"):
            raise RuntimeError(f"the episode was {result['reason']} by another caller after {result['steps']} steps")
        return EpisodeResult(float(result["fitness"]), int(result["steps"]), result["reason"], int(trial_seed),
                             int(trial_index), start_ns, time.perf_counter() - started)


# --- the graph as a fitness engine --------------------------------------------------------------------


def graph_trial_seed(key: int | Sequence[int]) -> int:
    """The sim trial set (an int64 ``trial_seed``) that stands for the trial set ``key``.

    An int key is a sim set already.  A tuple key, such as training's (seed, purpose, iteration), is
    hashed by ``numpy.random.SeedSequence`` into [2**62, 2**63): far from the small seeds of
    ``led-ros evaluate --seed`` and within a ROS int64 parameter.
    """
    if np.isscalar(key):
        return int(key)
    state = np.random.SeedSequence([int(v) for v in key]).generate_state(1, np.uint64)[0]
    return (1 << 62) | (int(state) >> 2)


def sim_trial(trials: Any, index: int) -> tuple[int, int]:
    """(trial_seed, trial_index) of trial ``index`` of ``trials``, as the sim addresses it."""
    seeds = np.asarray(trials.seeds[index])
    if seeds.shape != (2,) or seeds[0] < 0:
        raise ValueError(f"trial {index} is keyed {seeds.tolist()}: the sim runs trial k of a set (S,) only "
                         "(see graph_task)")
    return int(seeds[0]), int(seeds[1])


class GraphEngine:
    """A fast engine whose fitness evaluations run every episode through the graph.

    ``evaluate`` and ``evaluate_with_steps`` run each (sample, trial) episode on the sim with
    ``client``; every other attribute (demonstration learning, ``steps_per_trial``, ...) is the fast
    engine's.  The trials must be sim-addressable (``sim_trial``): use ``graph_task``.
    ``on_evaluate``, if given, is called with (params (P, n), trials, fitness (P, T)) after each
    evaluation.
    """

    def __init__(self, fast: Any, client: EpisodeClient, shape: NetworkShape, world: Any, task: str,
                 on_evaluate: Callable[[np.ndarray, Any, np.ndarray], None] | None = None) -> None:
        self._fast = fast
        self.client, self.shape, self.world, self.task = client, shape, world, task
        self.on_evaluate = on_evaluate
        self.episodes = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._fast, name)

    def evaluate_with_steps(self, params: np.ndarray, trials: Any) -> tuple[np.ndarray, np.ndarray]:
        """(fitness (P, T), steps (P, T)) of each of the P networks on each trial, through the graph."""
        params = self.shape.checked_params(params, batched=True)
        addresses = [sim_trial(trials, t) for t in range(len(trials))]
        fitness = np.empty((params.shape[0], len(trials)))
        steps = np.empty((params.shape[0], len(trials)), dtype=np.int64)
        for p in range(params.shape[0]):
            for t, (seed, index) in enumerate(addresses):
                result = self.client.run(params[p], self.shape, self.world, seed, index, self.task)
                fitness[p, t], steps[p, t] = result.fitness, result.steps
                self.episodes += 1
        if self.on_evaluate is not None:
            self.on_evaluate(params, trials, fitness)
        return fitness, steps

    def evaluate(self, params: np.ndarray, trials: Any) -> np.ndarray:
        return self.evaluate_with_steps(params, trials)[0]


def graph_task(task: Any, client: EpisodeClient,
               on_evaluate: Callable[[np.ndarray, Any, np.ndarray], None] | None = None) -> Any:
    """``task`` (a ``led_ros.tasks.Task``) with its fitness evaluations on the graph.

    Its engine becomes a ``GraphEngine``, and its trial sets sim sets: the set ``key`` becomes the sim
    set (``graph_trial_seed(key)``,), so trial k of it is what the sim runs for ``trial_seed``
    ``graph_trial_seed(key)`` and ``trial_index`` k.  Training on the graph therefore meets other
    trials than training on the fast engine with the same seed (deterministically so).
    """
    make_trials = task.spec.make_trials

    def sim_sets(world: Any, key: int | Sequence[int], n: int) -> Any:
        return make_trials(world, graph_trial_seed(key), n)

    engine = GraphEngine(task.engine, client, task.shape, task.world, task.name, on_evaluate)
    return dataclasses.replace(task, engine=engine, spec=dataclasses.replace(task.spec, make_trials=sim_sets))
