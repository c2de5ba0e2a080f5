"""QoS profiles of the node's topics, and conversion between rclpy QoS and the QoS stored in rosbag2 metadata."""

from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

# Camera frames: best effort, shallow; a late frame is worth less than the next one.
IMAGE = qos_profile_sensor_data
# ... but seeme_node reads only their stamps (every headset frame is a step that gets an estimate), so its
# subscription keeps 1 s of frames: a busy executor (measured: stalls over 166 ms on a shared 2-core machine) then
# delays frames instead of losing them. Best effort still matches every publisher.
IMAGE_CLOCK = QoSProfile(depth=30, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                         history=HistoryPolicy.KEEP_LAST)
# Headset pose and interactee bodies: reliable, a few messages of slack for a busy executor.
POSE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
INTERACTEE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# The scene cloud is published once and latched: reliable + transient local, so a late joiner still gets it.
SCENE_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Outputs.
ESTIMATE = QoSProfile(depth=30, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
MARKERS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

_REL = {
    QosReliability.RELIABLE: ReliabilityPolicy.RELIABLE,
    QosReliability.BEST_EFFORT: ReliabilityPolicy.BEST_EFFORT,
    QosReliability.SYSTEM_DEFAULT: ReliabilityPolicy.SYSTEM_DEFAULT,
    QosReliability.BEST_AVAILABLE: ReliabilityPolicy.BEST_AVAILABLE,
}
_DUR = {
    QosDurability.TRANSIENT_LOCAL: DurabilityPolicy.TRANSIENT_LOCAL,
    QosDurability.VOLATILE: DurabilityPolicy.VOLATILE,
    QosDurability.SYSTEM_DEFAULT: DurabilityPolicy.SYSTEM_DEFAULT,
    QosDurability.BEST_AVAILABLE: DurabilityPolicy.BEST_AVAILABLE,
}
_HIST = {
    QosHistory.KEEP_LAST: HistoryPolicy.KEEP_LAST,
    QosHistory.KEEP_ALL: HistoryPolicy.KEEP_ALL,
    QosHistory.SYSTEM_DEFAULT: HistoryPolicy.SYSTEM_DEFAULT,
}
_LIVE = {
    QosLiveliness.AUTOMATIC: LivelinessPolicy.AUTOMATIC,
    QosLiveliness.MANUAL_BY_TOPIC: LivelinessPolicy.MANUAL_BY_TOPIC,
    QosLiveliness.SYSTEM_DEFAULT: LivelinessPolicy.SYSTEM_DEFAULT,
    QosLiveliness.BEST_AVAILABLE: LivelinessPolicy.BEST_AVAILABLE,
}
# rmw reports "infinite" durations as this huge value; bags store it too. Such a duration means "not set".
_INFINITE_NS = 0x7FFFFFFFFFFFFFFF


def _duration(t: QosTime) -> Duration | None:
    ns = int(t.sec) * 1_000_000_000 + int(t.nsec)
    if ns <= 0 or ns >= _INFINITE_NS or t.sec >= 0x7FFFFFFF:
        return None
    return Duration(nanoseconds=ns)


def qos_from_bag(profiles: list[Qos], default_depth: int = 10) -> QoSProfile:
    """rclpy profile that offers what the recorded publishers offered.

    With several recorded publishers the weakest promise wins for reliability (best effort if any was) and the
    strongest for durability (transient local if any was, so a latched topic stays latched on replay).
    """
    if not profiles:
        return QoSProfile(depth=default_depth, reliability=ReliabilityPolicy.RELIABLE)
    reliability = ReliabilityPolicy.RELIABLE
    if any(p.reliability == QosReliability.BEST_EFFORT for p in profiles):
        reliability = ReliabilityPolicy.BEST_EFFORT
    durability = DurabilityPolicy.VOLATILE
    if any(p.durability == QosDurability.TRANSIENT_LOCAL for p in profiles):
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    first = profiles[0]
    history = _HIST.get(first.history, HistoryPolicy.KEEP_LAST)
    depth = max(int(p.depth) for p in profiles) or default_depth
    kwargs = {}
    for name in ("deadline", "lifespan", "liveliness_lease_duration"):
        d = _duration(getattr(first, name))
        if d is not None:
            kwargs[name] = d
    return QoSProfile(
        history=history,
        depth=depth,
        reliability=reliability,
        durability=durability,
        liveliness=_LIVE.get(first.liveliness, LivelinessPolicy.SYSTEM_DEFAULT),
        **kwargs,
    )


def _qos_time(d: Duration) -> QosTime:
    ns = d.nanoseconds
    if ns <= 0 or ns >= _INFINITE_NS:
        return QosTime(0x7FFFFFFF, 0xFFFFFFFF)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def qos_to_bag(profile: QoSProfile) -> Qos:
    """The rosbags Qos record of an rclpy profile (what ros2 bag record writes as offered_qos_profiles)."""
    inv = {v: k for k, v in _REL.items()}
    return Qos(
        history={v: k for k, v in _HIST.items()}.get(profile.history, QosHistory.KEEP_LAST),
        depth=int(profile.depth),
        reliability=inv.get(profile.reliability, QosReliability.RELIABLE),
        durability={v: k for k, v in _DUR.items()}.get(profile.durability, QosDurability.VOLATILE),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness={v: k for k, v in _LIVE.items()}.get(profile.liveliness, QosLiveliness.AUTOMATIC),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos_for(publisher_profiles: list[QoSProfile], depth: int = 100) -> QoSProfile:
    """A subscription profile compatible with every given publisher (for recording an unknown topic).

    Reliable only if every publisher is reliable; transient local only if every publisher is (a transient-local
    subscription does not match a volatile publisher).
    """
    if not publisher_profiles:
        return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in publisher_profiles)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publisher_profiles)
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )
