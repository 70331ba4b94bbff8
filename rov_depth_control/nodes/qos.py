"""QoS profiles of the node graph, defined once and reused by nodes and tests."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# The graph's streams: publishers offer reliable delivery with 4 s of the 500 Hz
# stream in their history, and the recorder subscribes with this profile (its queue
# deeper: nodes/recording.py), so that it misses nothing even when it is held up by a
# process start-up, and a message its transport dropped is still there when Fast DDS's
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
# A status is a state, not an event: latched so a late subscriber sees the current one.
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
# /clock of the lockstep plant: reliable so no time step is skipped by a reliable
# subscriber; rclpy's own time source subscribes best effort (compatible).
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
