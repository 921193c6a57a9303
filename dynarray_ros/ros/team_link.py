# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The fusion node's team link: its evidence shared on the team topics, the team-mates' added to its own.

When the ``robot_id`` parameter is set, `TeamLink` publishes the node's `acoustics.team_member`
increments on ``team_topic`` (std_msgs/UInt8MultiArray, `ros.codecs.team_evidence`; reliable, volatile)
and, every ``team_snapshot_period`` wall seconds, a snapshot (its own cumulative plus the sessions silent
for ``team_silent_after``) on ``team_snapshot_topic`` (reliable, transient local, depth 1: a robot that
joins later gets it at once). It subscribes to both and adds every team-mate's contribution once. The
node's ``source``/``sources``/``evidence_grid`` come from the team grid (extracted when the node's own
extraction is due), and ``source_alone`` carries the best source of the robot's own evidence.

Nothing waits on a team-mate: messages apply on arrival, in the executor thread, under the lock the node
holds around its localizer. The team member is made once the first pose has fixed the world frame (the
team's common frame; a saved grid is restored then and stays the robot's own); messages arriving earlier
wait in a bounded queue. Counters and the team
state go into the node's diagnostics as ``team: ...``.
"""

from collections import deque
import time

from geometry_msgs.msg import PointStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt8MultiArray

from dynarray_ros.acoustics.packet_fusion import FusionOutput
from dynarray_ros.acoustics.team_member import TeamMember
from dynarray_ros.ros.codecs.sources import point_stamped
from dynarray_ros.ros.codecs.team_evidence import read_team_message, team_message
from dynarray_ros.ros.node_base import declare_parameters, ParameterSpec as P

TEAM_PARAMETERS = (
    P('robot_id', '', 'Team mode: this robot\'s id on the team topics (empty: no team).', read_only=True),
    P('team_topic', '/team/evidence', 'Topic of the evidence increments (absolute: shared by the team).',
      read_only=True),
    P('team_snapshot_topic', '/team/evidence_snapshot', 'Topic of the cumulative snapshots (transient '
      'local).', read_only=True),
    P('team_interval', 1.0, 'Packet-stamp time one evidence increment covers (s).', 0.05, 3600.0,
      True),
    P('team_snapshot_period', 10.0, 'Wall time between two snapshots (s).', 0.1, 3600.0, True),
    P('team_silent_after', 15.0, 'A team-mate session silent this long is relayed in the snapshots, so a '
      'robot joining later still gets its evidence (wall s).', 0.1, 86400.0, True),
    P('team_depth', 100, 'Depth of the reliable increment publisher and subscription.', 1, 100000, True),
)
#: messages kept until the team member exists (the first used packet)
EARLY_MESSAGES = 256


class TeamLink:
    """The node side of team mode (module docstring); ``create`` returns None when no ``robot_id``."""

    @classmethod
    def create(cls, node, lock):
        """Declare the team parameters on ``node``; a link when ``robot_id`` is set, else None."""
        declare_parameters(node, TEAM_PARAMETERS)
        return cls(node, lock) if node.param('robot_id') else None

    def __init__(self, node, lock):
        self.node = node
        self.lock = lock
        self.member = None
        self._early = deque(maxlen=EARLY_MESSAGES)
        depth = int(node.param('team_depth'))
        reliable = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                              depth=depth)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.pub = node.create_publisher(UInt8MultiArray, node.param('team_topic'), reliable)
        self.pub_snapshot = node.create_publisher(UInt8MultiArray, node.param('team_snapshot_topic'), latched)
        self.pub_alone = node.create_publisher(PointStamped, 'source_alone', 10)
        node.create_subscription(UInt8MultiArray, node.param('team_topic'), self._on_message, reliable)
        # many publishers, each with its own last snapshot: a deep reader takes all of them at once
        snapshots_in = QoSProfile(depth=depth, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                  reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(UInt8MultiArray, node.param('team_snapshot_topic'), self._on_message,
                                 snapshots_in)
        node.create_timer(float(node.param('team_snapshot_period')), self._on_snapshot_timer)
        node.get_logger().info(f'team mode: robot {node.param("robot_id")!r} on {node.param("team_topic")}')

    # ----------------------------------------------------------------- executor thread
    def _on_message(self, msg):
        try:
            message = read_team_message(msg)
        except ValueError as exc:
            self.node._warn('team: unreadable messages', f'team message refused: {exc}')
            return
        arrival = time.monotonic()
        with self.lock:
            if self.member is None and self.node.odometry.fixed_frame is None:
                self._early.append((message, arrival))
                return
            if self.member is None:
                self._start()
            notes = self.member.receive(message, arrival)
        for note in notes:
            self.node._warn('team: contributions not applied', note)

    def _on_snapshot_timer(self):
        with self.lock:
            if self.member is None and self.node.odometry.fixed_frame is None:
                return
            if self.member is None:
                self._start()
            message = self.member.snapshot(time.monotonic(), float(self.node.param('team_silent_after')))
            self._sample()
        if message is not None:
            self.pub_snapshot.publish(team_message(message))

    def _sample(self):
        diag = self.node.diag
        for name, value in self.member.ledger.counters.items():
            diag.set_value('team: ' + name, value)
        diag.set_value('team: sessions', len(self.member.ledger.sessions))
        diag.set_value('team: increments published', self.member.builder.next_seq)
        team = self.member.ledger.team_sum
        diag.set_value('team: evidence sum', f'{float(team.sum()):.6g}')

    # ----------------------------------------------------------------- worker thread
    def after_packet(self, stamp, out: FusionOutput, header_stamp) -> FusionOutput:
        """
        After a used packet (stamp s): publish a due increment and ``source_alone``; the team output.

        ``out``: the node's own `FusionOutput`; returned with the team grid's clusters (and evidence copy
        when one is due).
        """
        with self.lock:
            if self.member is None:
                self._start()
            increment = self.member.after_packet(stamp)
        if increment is not None:
            self.pub.publish(team_message(increment))
        return self.team_output(out, header_stamp)

    def team_output(self, out: FusionOutput, header_stamp) -> FusionOutput:
        """``out`` with the team grid's clusters when it has an extraction's, and its evidence copy."""
        with self.lock:
            if self.member is None:
                self._start()
            clusters = self.member.sources() if out.extracted else None
            evidence = self.member.team_log_odds() if out.evidence is not None else None
        alone = out.clusters[0].centroid if out.clusters else None
        if alone is not None:
            self.pub_alone.publish(point_stamped(alone, self.node.world_frame, header_stamp))
        return FusionOutput(clusters, evidence, out.packet)

    def _start(self):
        """Make the team member (the lock held) and apply the messages that came before it."""
        self.member = TeamMember(self.node.localizer, self.node.param('robot_id'), self.node.world_frame,
                                 interval_s=float(self.node.param('team_interval')))
        for message, arrival in self._early:
            self.member.receive(message, arrival)
        self._early.clear()

    def own_reset(self):
        """Note that the node cleared its evidence: the next increment takes it back from the team."""
        with self.lock:
            if self.member is not None:
                self.member.own_reset()

    def close(self):
        """
        Publish what is not yet published (an increment, then a snapshot) before the node goes.

        Only while the node's context is up: after a signal has shut it down nothing can be sent, and the
        last interval's evidence stays with the robot (its team-mates have everything before it).
        """
        if not self.node.context.ok():
            return
        with self.lock:
            if self.member is None or self.node.localizer.last_stamp is None:
                return
            increment = self.member.flush(self.node.localizer.last_stamp)
            snapshot = self.member.snapshot(time.monotonic(), float(self.node.param('team_silent_after')))
        self.pub.publish(team_message(increment))
        if snapshot is not None:
            self.pub_snapshot.publish(team_message(snapshot))
