"""``esdi replay BAG``: play a bag into the running ROS graph (the ``replay`` node).

Uses the environment's ROS_DOMAIN_ID (no isolation: the point is to feed other nodes)."""
from __future__ import annotations

NAME = 'replay'
HELP = ('play a recorded bag: republish its messages (serialized bytes) with their recorded timing and QoS '
        '(rate, loop, start offset, topic filter, optional /clock)')


def add_arguments(p):
    p.add_argument('bag', help='bag directory (or .mcap file)')
    p.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default 1)')
    p.add_argument('--loop', action='store_true', help='play again and again until Ctrl-C')
    p.add_argument('--start-offset', type=float, default=0.0, metavar='SECONDS',
                   help='skip this much simulated time from the start of the bag')
    p.add_argument('--topics', nargs='+', default=None, metavar='TOPIC', help='play only these topics')
    p.add_argument('--clock', type=float, default=0.0, metavar='HZ', dest='clock_rate',
                   help="publish /clock from the playback time at HZ instead of the bag's /clock messages")
    p.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                   help='before playing, wait until every topic has N matched subscriptions')
    p.add_argument('--queue-depth', type=int, default=1000, help='publisher queue depth (default 1000)')


def run(args) -> int:
    from rclpy.parameter import Parameter

    from ..nodes import replay
    over = [Parameter('bag', value=str(args.bag)), Parameter('rate', value=float(args.rate)),
            Parameter('loop', value=bool(args.loop)), Parameter('start_offset', value=float(args.start_offset)),
            Parameter('clock_rate', value=float(args.clock_rate)),
            Parameter('wait_for_subscribers', value=int(args.wait_for_subscribers)),
            Parameter('queue_depth', value=int(args.queue_depth))]
    if args.topics:
        over.append(Parameter('topics', value=list(args.topics)))
    return replay.run(over, args=[])
