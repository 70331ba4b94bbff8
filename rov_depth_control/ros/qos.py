"""QoS profiles of the node graph, defined once and reused by nodes and tests."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# The graph's streams: publishers offer reliable delivery with 4 s of the 500 Hz
# stream in their history, and the recorder subscribes with this profile (its queue
# deeper: nodes/recorder_setup.py), so that it misses nothing even when it is held up
# by a process start-up, and a message its transport dropped is still there when Fast DDS's
# default heartbeat (every 3 s, outside `rov-depth sil`'s profile) asks for it again.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# Control loops want the newest sample, never a backlog: sensor-data style, best
# effort (compatible with a reliable publisher).
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
# Lockstep publishers and subscriptions: reliable and transient_local with a deep
# history, so a node that joins late (or matches after the first publication)
# still receives every step from the start: the loop never loses sample 0. Deep
# also because nothing in the loop waits for the recorder: a message its busy
# transport dropped can be resent only while the writer still holds it (10 s of
# the 500 Hz stream; 2000 = 4 s lost a resend in 1 of 16 full cases).
LOCKSTEP_LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.TRANSIENT_LOCAL)
# A status is a state, latched so a late subscriber sees the current one (the newest of
# its history), and each change is an event a recorder must not miss. A reliable writer
# keeping one sample drops a change not yet acknowledged (a GAP: the subscriber's
# middleware counts it lost) when the next one is published: a stalled recorder whose
# transport dropped data lost status changes in runs where the streams lost none. So the
# streams' history: a status changes at most once per control tick, which publishes one
# thrust (STREAM_QOS in real time), so a change is resendable at least as long as that
# tick's thrust. A late joiner gets up to that many past changes, oldest first: a
# KEEP_LAST 1 subscriber keeps the current one, `ros2 topic echo` (depth 5) prints the
# last five changes, as for rcl's latched /rosout (depth 1000).
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_QOS.depth,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
# /clock of the lockstep plant: reliable so no time step is skipped by a reliable
# subscriber; rclpy's own time source subscribes best effort (compatible).
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
