"""Episodes through the node graph: a lockstep client of the sim's services and topics.

``EpisodeClient`` runs one episode of a network controller on a sim node (``led_ros.nodes.sim``,
in this process or another), exactly as any ROS controller would:

1. if the sim's ``task``, ``trial_seed``, ``trial_index`` or ``trial_steps`` parameters are not
   the episode's, it sets them through the sim's standard parameter service
   (``<sim>/set_parameters_atomically``);
2. it calls the sim's ``reset`` service, which answers with the episode's ``start_stamp``;
3. it answers each observation of that episode once with a ``cmd_vel`` command from the network
   (lockstep: every command is one step).  An observation is the scans of one stamp: ``ir`` for
   exploration; ``ir``, ``camera/red`` and ``camera/blue`` for positioning, answered once all
   three have arrived (the task's ``ros_layout``);
4. the episode is over when the sim publishes its ``episode/result`` (same ``start_stamp``).

Observations of other episodes (older stamps, the sim's autostarted episode) are never answered,
and the step-0 observation, which the sim publishes before its reset response is sent, is kept until
that response says which episode it belongs to.  Every wait (the service, its answer, the next
observation) is bounded by ``timeout``; a sim that stops answering raises ``SimUnavailable``.

**Learning episodes** (``run(..., learning=Learning(...))``) also learn from a teacher: whoever
publishes ``teaching_input`` (the client's ``teacher`` topic; the demonstrator node, a teleop
node, a person), a geometry_msgs/TwistStamped stamped like the observation it answers.  Each
(observation, teaching input) pair is one pattern of per-pattern backprop, as in the fast engine:
when the network drives, its next action waits until the pattern of the step before has been
learned; when the teacher drives (offline learning), its teaching input is sent on as the command.
A teacher that stops answering for ``timeout`` s raises ``SimUnavailable``.

The client waits in one of two ways:

* with ``executor`` given, it drives that executor itself, ``spin_once`` until the awaited thing is
  done (a test, or any single-threaded program whose sim and client share that executor);
* without it, another thread spins the node (the learner node's executor) and the client, called
  from a worker thread, sleeps on a condition that the callbacks notify.

Either way the completion test is a plain flag checked after every callback, not
``spin_until_future_complete``, whose per-call set-up costs 5-30 ms against ~0.4 ms for a service
round trip in one process.

``GraphEngine`` wraps a task's fast engine so that its fitness evaluations (``evaluate``,
``evaluate_with_steps``) and its demonstration learning (``train_online``, ``batch_updates``)
run every episode through the graph, while everything else stays in the fast engine.  The sim
names a trial by one int64 set seed and an index, so ``graph_task`` also maps the training's trial
sets, which are keyed by tuples such as (seed, purpose, iteration), onto sim sets
(``graph_trial_seed``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan
from std_srvs.srv import Trigger

from led_ros import messages as m
from led_ros.core.network import NetworkShape, forward, gradient
from led_ros.core.patterns import Driver, LearnResult
from led_ros.engines.pymunk_common import NetworkPolicy
from led_ros.nodes import qos
from led_ros.tasks import DEFAULT_TASK, get_task
from led_ros.worlds.drive import speed_to_target

__all__ = ["EpisodeClient", "EpisodeResult", "GraphEngine", "Learning", "SimUnavailable", "graph_task",
           "graph_trial_seed", "sim_trial"]


_MAX_TEACHING = 64  # teaching inputs kept for observations not yet answered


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


class Learning:
    """Demonstration learning during a graph episode, from the teacher's ``teaching_input``.

    ``driver``: who drives (``Driver.NETWORK``: the network, which learns online as it drives;
    ``Driver.DEMONSTRATOR``: the teacher, whose teaching input is sent on as the command).
    ``online`` True: each pattern updates the network before its next action (per-pattern
    backprop, as the fast engine's ``train_online``); False: the patterns' weight changes are
    summed into ``change`` and the network is left as it was (``batch_updates``).  After the
    episode, ``params`` and ``change`` hold the result and ``squared_error`` the summed squared
    teaching error (outputs in [0, 1]), ``patterns`` how many patterns were learned.
    """

    def __init__(self, params: np.ndarray, shape: NetworkShape, lr: float, driver: Driver, online: bool) -> None:
        self.shape, self.lr, self.driver, self.online = shape, float(lr), Driver(driver), bool(online)
        self.params = np.array(params, dtype=np.float64)  # the network the episode runs, updated in place
        self.change = np.zeros(shape.n_params)
        self.squared_error = 0.0
        self.patterns = 0

    def learn(self, inputs: np.ndarray, teaching: tuple[float, float], vmax: float) -> None:
        """One pattern: the inputs and the teacher's wheel speeds (m/s) at that state."""
        target = np.array([[speed_to_target(teaching[0], vmax), speed_to_target(teaching[1], vmax)]])
        x = inputs[None, :]
        out = forward(self.shape, self.params, x)
        step = self.lr * gradient(self.shape, self.params, x, target)
        (self.params if self.online else self.change)[:] += step
        self.squared_error += float(np.sum((target - out) ** 2))
        self.patterns += 1


class _Episode:
    """The state of the episode being run (shared between the callbacks and the caller).

    An observation (the scans of one stamp) is ``waiting`` until it can be answered: at once when
    nothing is learned; when the teacher drives, once its teaching input for that stamp came; when
    the network learns online as it drives, once the teaching input of the step before has been
    learned (so every action comes from the network updated by every earlier pattern, as in the
    fast engine).
    """

    def __init__(self, policy: NetworkPolicy, vmax: float, axle: float, scans: Sequence[tuple[str, int]],
                 learning: Learning | None) -> None:
        self.policy, self.vmax, self.axle, self.learning = policy, vmax, axle, learning
        self.observations = m.ObservationAssembler(scans)
        self.start_ns: int | None = None  # known once the reset response arrived
        self.answered = -1  # stamp (ns) of the last observation answered
        self.steps = 0  # observations answered
        self.waiting: tuple[int, np.ndarray] | None = None  # an observation not yet answered
        self.untaught: tuple[int, np.ndarray] | None = None  # answered, its teaching input not yet learned
        self.teaching: dict[int, tuple[float, float]] = {}  # teaching inputs by stamp, not yet used
        self.result: dict | None = None
        self.last_progress = time.monotonic()

    @property
    def done(self) -> bool:
        return self.result is not None and self.untaught is None


class EpisodeClient:
    """Runs lockstep episodes of a network on the sim whose services and topics ``node`` sees.

    ``node``: the node that owns the client's entities (a ``cmd_vel`` publisher; subscriptions to
    the observation scans, ``episode/result`` and the teacher; the ``reset`` and parameter service
    clients), under the relative names of ``msg_docs/topics.md``, so the node's namespace picks the
    graph.  ``sim_node``: the sim's node name (relative, resolved in that namespace) for its
    parameter service.  ``teacher``: the topic of teaching inputs (geometry_msgs/TwistStamped,
    stamped like the observation they answer) that learning episodes learn from.
    ``executor``: see the module docstring.  ``timeout``: s of wall time for every wait.
    ``callback_group``: for the entities, when a multi-threaded executor spins ``node``.
    """

    def __init__(self, node: Node, *, sim_node: str = "sim", teacher: str = m.TOPIC_TEACHING, executor: Any = None,
                 timeout: float = 10.0, callback_group: Any = None) -> None:
        if not timeout > 0:
            raise ValueError(f"timeout must be > 0 s, got {timeout}")
        self.node = node
        self.executor = executor
        self.timeout = float(timeout)
        self._cv = threading.Condition()
        self._episode: _Episode | None = None
        self._early: list[tuple[str, LaserScan]] = []  # scans that came before the reset response
        self._sim_parameters: dict[str, Any] | None = None  # what the sim was last seen to run
        self._group = callback_group
        self._cmd_pub = node.create_publisher(Twist, m.TOPIC_CMD_VEL, qos.STREAM,
                                              event_callbacks=qos.fast_publisher_events(), callback_group=self._group)
        self._cmd_msg = Twist()  # rewritten for every command (``messages.twist_msg``)
        self._scan_subs: dict[str, Any] = {}
        self._subscribe_scans([m.TOPIC_IR])
        self._result_sub = node.create_subscription(DiagnosticArray, m.TOPIC_RESULT, self._result_callback, qos.STREAM,
                                                    callback_group=self._group)
        self._teacher_sub = node.create_subscription(TwistStamped, teacher, self._teaching_callback, qos.STREAM,
                                                     event_callbacks=qos.fast_subscription_events(),
                                                     callback_group=self._group)
        self._reset = node.create_client(Trigger, m.SERVICE_RESET, callback_group=self._group)
        self._set_parameters = node.create_client(SetParametersAtomically, f"{sim_node}/set_parameters_atomically",
                                                  callback_group=self._group)

    @property
    def teacher_topic(self) -> str:
        return self._teacher_sub.topic_name

    def _subscribe_scans(self, topics: Sequence[str]) -> None:
        """A subscription per scan topic, made when a task first needs it (as the sim's publishers)."""
        for topic in topics:
            if topic not in self._scan_subs:
                self._scan_subs[topic] = self.node.create_subscription(
                    LaserScan, topic, functools.partial(self._scan_callback, topic), qos.STREAM,
                    event_callbacks=qos.fast_subscription_events(), callback_group=self._group)

    def destroy(self) -> None:
        self.node.destroy_publisher(self._cmd_pub)
        for sub in (*self._scan_subs.values(), self._result_sub, self._teacher_sub):
            self.node.destroy_subscription(sub)
        for client in (self._reset, self._set_parameters):
            self.node.destroy_client(client)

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
            return (self._reset.service_is_ready() and self._scan_subs[m.TOPIC_IR].get_publisher_count() >= 1
                    and self._cmd_pub.get_subscription_count() >= 1
                    and node.count_publishers(self._result_sub.topic_name) >= 1)

        return self._wait(ready, self.timeout if timeout is None else timeout)

    # --- callbacks ----------------------------------------------------------------------------

    def _scan_callback(self, topic: str, msg: LaserScan) -> None:
        episode = self._episode
        if episode is None or topic not in episode.observations.topics:
            return
        with self._cv:
            if episode.start_ns is None:  # the step-0 observation, before the reset response
                self._early.append((topic, msg))
                return
            self._take_scan(episode, topic, msg)

    def _take_scan(self, episode: _Episode, topic: str, msg: LaserScan) -> None:
        stamp = m.ns_from_time(msg.header.stamp)
        assert episode.start_ns is not None  # scans are taken once the reset response has set it
        if stamp < episode.start_ns or stamp <= episode.answered or episode.result is not None:
            return  # another episode's, or a resend of one already answered
        try:
            complete = episode.observations.add(topic, msg)
        except m.MalformedMessage as exc:
            self.node.get_logger().warn(f"dropped {topic}: {exc}", throttle_duration_sec=2.0)
            return
        if complete is not None:
            episode.waiting = complete
            self._advance(episode)

    def _teaching_callback(self, msg: TwistStamped) -> None:
        episode = self._episode
        if episode is None or episode.learning is None:
            return
        try:
            v, w = m.twist_from_msg(msg.twist)
        except m.MalformedMessage as exc:
            self.node.get_logger().warn(f"dropped teaching input: {exc}", throttle_duration_sec=2.0)
            return
        stamp = m.ns_from_time(msg.header.stamp)
        with self._cv:
            if stamp <= episode.answered and (episode.untaught is None or stamp != episode.untaught[0]):
                return  # a teaching input already used, or one for an older episode
            episode.teaching[stamp] = m.twist_to_wheels(v, w, episode.axle, episode.vmax)
            while len(episode.teaching) > _MAX_TEACHING:
                del episode.teaching[min(episode.teaching)]
            if episode.start_ns is not None:
                self._advance(episode)

    def _advance(self, episode: _Episode) -> None:
        """Learn and answer what can be learned and answered now (called holding the lock)."""
        learning = episode.learning
        if episode.untaught is not None:
            stamp, inputs = episode.untaught
            teaching = episode.teaching.pop(stamp, None)
            if teaching is None:
                return  # the next action must wait for this pattern
            assert learning is not None  # an answered observation waits for teaching only when learning
            learning.learn(inputs, teaching, episode.vmax)
            if learning.online:
                episode.policy.params = learning.params  # the next action runs the updated network
            episode.untaught = None
            episode.last_progress = time.monotonic()
            self._cv.notify_all()
        if episode.waiting is None or episode.result is not None:
            return
        # Until cmd_vel has a subscriber a command would be lost: the observation then stays
        # waiting, and the sim's resend of it gets the answer.
        if self._cmd_pub.get_subscription_count() == 0:
            return
        stamp, inputs = episode.waiting
        if learning is not None and learning.driver == Driver.DEMONSTRATOR:
            teaching = episode.teaching.pop(stamp, None)
            if teaching is None:
                return  # the teacher drives: wait for its action
            learning.learn(inputs, teaching, episode.vmax)
            v_left, v_right = teaching
        else:
            v_left, v_right = episode.policy.wheel_speeds(inputs, episode.vmax)
            if learning is not None:
                episode.untaught = (stamp, inputs)
        episode.waiting = None
        episode.observations.forget_until(stamp)
        episode.answered = stamp
        episode.steps += 1
        episode.last_progress = time.monotonic()
        v, w = m.wheels_to_twist(v_left, v_right, episode.axle)
        self._cmd_pub.publish(m.twist_msg(v, w, out=self._cmd_msg))
        if episode.untaught is not None and stamp in episode.teaching:
            self._advance(episode)  # the teaching input came first

    def _result_callback(self, msg: DiagnosticArray) -> None:
        episode = self._episode
        if episode is None or episode.start_ns is None:
            return
        try:
            result = m.result_from_msg(msg)
        except m.MalformedMessage:
            return
        if m.result_start_ns(result) == episode.start_ns:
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

    def _wait_for_publishers(self, subs: Sequence[Any], what: str) -> None:
        """Wait until each of the subscriptions ``subs`` has a publisher; SimUnavailable naming ``what``."""
        if not self._wait(lambda: all(sub.get_publisher_count() >= 1 for sub in subs), self.timeout):
            missing = [sub.topic_name for sub in subs if sub.get_publisher_count() < 1]
            raise SimUnavailable(f"no {what} publishes on {', '.join(missing)} ({self.timeout:g} s)")

    def run(self, params: np.ndarray, shape: NetworkShape, world: Any, trial_seed: int, trial_index: int,
            task: str = DEFAULT_TASK, learning: Learning | None = None) -> EpisodeResult:
        """One lockstep episode of the network ``params`` (``shape``) on trial ``trial_index`` of the sim's
        set (``trial_seed``,), ``world.trial_steps`` steps; the sim's result.

        ``world`` gives the episode's length, the wheel rule (``max_wheel_speed``, ``axle``) and the
        observation's scans: it must be the world the sim runs.  With ``learning`` the network
        learns from the teacher during the episode: it runs ``learning.params`` (pass them as
        ``params``), which it updates.  Raises SimUnavailable if the sim or the teacher
        stops answering for ``timeout`` s, RuntimeError if the episode is ended by someone else.
        """
        wanted = {"task": task, "trial_seed": int(trial_seed), "trial_index": int(trial_index),
                  "trial_steps": int(world.trial_steps)}
        scans = get_task(task).ros_layout(world).scan_sizes()
        self._subscribe_scans([topic for topic, _ in scans])
        policy = NetworkPolicy(shape, params if learning is None else learning.params)
        started = time.perf_counter()
        for _attempt in range(2):
            self._ensure_parameters(wanted)
            self._wait_for_publishers([self._scan_subs[topic] for topic, _ in scans], "sim")
            if learning is not None:
                self._wait_for_publishers([self._teacher_sub], "teacher")
            episode = _Episode(policy, float(world.max_wheel_speed), float(world.axle), scans, learning)
            with self._cv:
                self._early = []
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
            for old in [k for k in episode.teaching if k < start_ns]:
                del episode.teaching[old]
            early, self._early = self._early, []
            for topic, msg in early:
                self._take_scan(episode, topic, msg)
            self._advance(episode)

        def stalled() -> bool:
            return time.monotonic() - episode.last_progress > self.timeout

        try:
            while not episode.done:
                self._wait(lambda: episode.done or stalled(), self.timeout)
                if not episode.done and stalled():
                    if episode.result is not None or (episode.waiting is not None and learning is not None):
                        raise SimUnavailable(f"no teaching input on {self.teacher_topic} for {self.timeout:g} s "
                                             f"(step {episode.steps} of trial {trial_index} of set ({trial_seed},))")
                    raise SimUnavailable(
                        f"no observation from the sim for {self.timeout:g} s (step {episode.steps} of "
                        f"{world.trial_steps} of trial {trial_index} of set ({trial_seed},))")
        finally:
            self._episode = None
        result = episode.result
        assert result is not None  # a done episode has its result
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
        return int(cast(int, key))
    state = np.random.SeedSequence([int(v) for v in cast(Sequence[int], key)]).generate_state(1, np.uint64)[0]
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
    evaluation; ``on_episode``, if given, after each episode (the learner's progress reports).
    """

    def __init__(self, fast: Any, client: EpisodeClient, shape: NetworkShape, world: Any, task: str,
                 on_evaluate: Callable[[np.ndarray, Any, np.ndarray], None] | None = None,
                 on_episode: Callable[[], None] | None = None) -> None:
        self._fast = fast
        self.client, self.shape, self.world, self.task = client, shape, world, task
        self.on_evaluate = on_evaluate
        self.on_episode = on_episode
        self.episodes = 0

    def _episode_done(self) -> None:
        self.episodes += 1
        if self.on_episode is not None:
            self.on_episode()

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
                self._episode_done()
        if self.on_evaluate is not None:
            self.on_evaluate(params, trials, fitness)
        return fitness, steps

    def evaluate(self, params: np.ndarray, trials: Any) -> np.ndarray:
        return self.evaluate_with_steps(params, trials)[0]

    def train_online(self, params: np.ndarray, trials: Any, lr: float, driver: Driver) -> LearnResult:
        """The fast engine's ``train_online``, through the graph: per-pattern backprop on the
        teacher's teaching inputs, trial after trial, the network (``Driver.NETWORK``) or the
        teacher (``Driver.DEMONSTRATOR``) driving."""
        learning = Learning(self.shape.checked_params(params, batched=False), self.shape, lr, driver, online=True)
        fitness, steps = self._learn([learning] * len(trials), trials)
        return LearnResult(learning.params.copy(), fitness, learning.squared_error / (2 * max(learning.patterns, 1)),
                           steps)

    def batch_updates(self, params: np.ndarray, trials: Any, lr: float, driver: Driver) -> LearnResult:
        """The fast engine's ``batch_updates``, through the graph: each trial's summed weight change
        (T, n) on the teacher's teaching inputs, not applied."""
        params = self.shape.checked_params(params, batched=False)
        learnings = [Learning(params, self.shape, lr, driver, online=False) for _ in range(len(trials))]
        fitness, steps = self._learn(learnings, trials)
        squared = sum(learning.squared_error for learning in learnings)
        patterns = sum(learning.patterns for learning in learnings)
        return LearnResult(np.array([learning.change for learning in learnings]), fitness,
                           squared / (2 * max(patterns, 1)), steps)

    def _learn(self, learnings: Sequence[Learning], trials: Any) -> tuple[np.ndarray, np.ndarray]:
        """Run trial t with ``learnings[t]``; (fitness (T,), steps (T,))."""
        fitness = np.empty(len(trials))
        steps = np.empty(len(trials), dtype=np.int64)
        for t, learning in enumerate(learnings):
            seed, index = sim_trial(trials, t)
            result = self.client.run(learning.params, self.shape, self.world, seed, index, self.task, learning)
            fitness[t], steps[t] = result.fitness, result.steps
            self._episode_done()
        return fitness, steps


def graph_task(task: Any, client: EpisodeClient,
               on_evaluate: Callable[[np.ndarray, Any, np.ndarray], None] | None = None,
               on_episode: Callable[[], None] | None = None) -> Any:
    """``task`` (a ``led_ros.tasks.Task``) with its fitness evaluations on the graph.

    Its engine becomes a ``GraphEngine``, and its trial sets sim sets: the set ``key`` becomes the sim
    set (``graph_trial_seed(key)``,), so trial k of it is what the sim runs for ``trial_seed``
    ``graph_trial_seed(key)`` and ``trial_index`` k.  Training on the graph therefore meets other
    trials than training on the fast engine with the same seed (deterministically so).
    """
    make_trials = task.spec.make_trials

    def sim_sets(world: Any, key: int | Sequence[int], n: int) -> Any:
        return make_trials(world, graph_trial_seed(key), n)

    engine = GraphEngine(task.engine, client, task.shape, task.world, task.name, on_evaluate, on_episode)
    return dataclasses.replace(task, engine=engine, spec=dataclasses.replace(task.spec, make_trials=sim_sets))
