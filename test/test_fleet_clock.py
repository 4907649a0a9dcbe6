"""The fleet's lockstep barrier in isolation (esdi_ros.nodes.fleet_clock and the plants'
``clock_source: fleet``, esdi_ros.nodes.stepping), on stand-in objects: no robot's step k+1
starts before every robot's input of step k is in, whatever the order of arrival."""
import types

import pytest

from esdi_ros.core import cdr

pytest.importorskip('rclpy')

from esdi_ros.nodes.fleet_clock import FleetClock  # noqa: E402
from esdi_ros.nodes.stepping import SteppingPlant  # noqa: E402

H = 0.005


class Pub:
    def __init__(self):
        self.sent = []

    def publish(self, data):
        self.sent.append(cdr.stamp_ns(cdr.CLOCK, data))


def clock_stub(robots=('a', 'b', 'c'), n=3):
    c = types.SimpleNamespace(robots=robots, got=set(), k=0, n=n, h=H, state='running', clock_pub=Pub(),
                              input=types.SimpleNamespace(name='force'), failed=None, done=False)
    c._robot = lambda i: robots[i]
    c.fail = lambda msg: setattr(c, 'failed', msg)
    c.complete = lambda: setattr(c, 'done', True)
    c.last_step = 0.0
    return c


def test_the_clock_ticks_only_when_every_robot_has_sent_its_input():
    c = clock_stub()
    for i in (2, 0):
        FleetClock.arrived(c, i)
    assert c.clock_pub.sent == []                      # robot b is behind: no t_1 yet
    FleetClock.arrived(c, 1)
    assert c.clock_pub.sent == [5_000_000] and c.k == 1 and c.got == set()
    for i in (1, 2, 0):
        FleetClock.arrived(c, i)
    for i in (0, 1):
        FleetClock.arrived(c, i)
    assert c.clock_pub.sent == [5_000_000, 10_000_000] and not c.done
    FleetClock.arrived(c, 2)
    assert c.clock_pub.sent[-1] == 15_000_000 and c.done          # t_N: the run's end


def test_a_second_input_of_one_robot_in_a_step_is_an_error_naming_it():
    c = clock_stub()
    FleetClock.arrived(c, 0)
    FleetClock.arrived(c, 0)
    assert c.failed == "robot 'a': a second force for step 0 (t = 0 s): a sample was duplicated"
    assert c.clock_pub.sent == []


def plant_stub():
    p = types.SimpleNamespace(own_clock=False, tick=-1, k=0, pending=None, h=H, state='waiting', steps=[])
    p.start = lambda: setattr(p, 'state', 'running')

    def advance(u):
        p.steps.append((p.k, u))
        p.k += 1
    p.advance = advance
    return p


def tick(p, k):
    SteppingPlant.on_tick(p, cdr.encode_clock(int(round(k * H * 1e9))))


def test_a_fleet_plant_steps_once_its_input_and_the_next_tick_are_in_either_order():
    p = plant_stub()
    tick(p, 0)
    assert p.state == 'running' and p.steps == []      # /clock t_0: the start
    SteppingPlant.lockstep_input(p, 'f0')
    assert p.steps == [] and p.pending == 'f0'          # its force of step 0, but not every robot's yet
    tick(p, 1)
    assert p.steps == [(0, 'f0')] and p.pending is None
    tick(p, 2)                                          # the tick first (its force is late here)
    assert p.steps == [(0, 'f0')]
    SteppingPlant.lockstep_input(p, 'f1')
    assert p.steps == [(0, 'f0'), (1, 'f1')]
    tick(p, 2)                                          # a repeated tick changes nothing
    SteppingPlant.lockstep_input(p, 'f2')
    assert p.steps == [(0, 'f0'), (1, 'f1')] and p.pending == 'f2'
