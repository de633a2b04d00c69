# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
import os

# Deterministic, quiet thread use on a shared 2-core machine.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

from pathlib import Path  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402

from audio_pouring.graph.env import apply_to_this_process  # noqa: E402
from audio_pouring.graph.env import ros_env  # noqa: E402
import pytest  # noqa: E402

# One isolated ROS graph for this test run (a distinct domain per run, loopback
# discovery, logs in a temp folder); closed-loop tests make their own.
WORKDIR = Path(tempfile.mkdtemp(prefix='audio_pouring_test_'))
apply_to_this_process(ros_env(workdir=WORKDIR))


TIERS = ('unit', 'node', 'graph', 'hardware', 'lint')


def pytest_collection_modifyitems(config, items):
    """Mark each test with its tier, its folder's name: `pytest -m unit` runs in seconds."""
    for item in items:
        tier = item.path.parent.name
        if tier in TIERS:
            item.add_marker(tier)


def pytest_sessionfinish(session, exitstatus):
    """Remove this run's ROS logs when every test passed; keep them to read when not."""
    if exitstatus == 0:
        shutil.rmtree(WORKDIR, ignore_errors=True)


@pytest.fixture
def ros():
    """Give an in-process node test a fresh default rclpy context."""
    import rclpy

    rclpy.init()
    yield rclpy
    rclpy.try_shutdown()


@pytest.fixture(scope='session')
def tiny_model(tmp_path_factory):
    """
    Save a small, untrained model file with realistic normalisation.

    Enough for node plumbing tests, which must not depend on the shipped model.
    """
    from audio_pouring.core.model import ModelConfig
    from audio_pouring.core.model import PouringNet
    from audio_pouring.core.model import save_model
    import torch

    torch.manual_seed(0)
    model = PouringNet(ModelConfig(norm_mean=tuple([-60.0] * 257), norm_std=tuple([20.0] * 257)))
    path = tmp_path_factory.mktemp('model') / 'tiny.pt'
    save_model(model.eval(), path)
    return path
