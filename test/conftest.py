"""Test-session set-up shared by every test.

DDS isolation: this session picks its own ROS_DOMAIN_ID (from its process id, in
1..200 so Fast DDS port numbers stay valid) and keeps discovery on this machine, so
parallel sessions and other runs on the machine do not hear each other.  Child
processes (nodes started by tests) inherit both variables.
"""
import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'

os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 200)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('MPLBACKEND', 'Agg')


@pytest.fixture
def config_dir():
    return CONFIG
