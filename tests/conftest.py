"""Shared fixtures: the seed's 18 G brachytherapy needle (seed 000, §II-C)."""

from __future__ import annotations

import math
import os

import pytest
from hypothesis import settings

from needlebend import Needle

# CI runs the property tests on a fixed sequence of examples (reproducible verdicts); local runs
# explore new examples every time, and keep failures in .hypothesis/ to replay.
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

#: Seed 000 §II-C: E = 200 GPa, r_in = 0.5 mm, r_out = 0.635 mm. The seed's
#: K = 3.93 N·m/rad at n = 50 (eq. 9) corresponds to L = 200 mm.
SEED_E = 200e9
SEED_R_OUT = 0.635e-3
SEED_R_IN = 0.5e-3
SEED_LENGTH = 0.200
SEED_I = math.pi * (SEED_R_OUT**4 - SEED_R_IN**4) / 4.0
SEED_EI = SEED_E * SEED_I


@pytest.fixture
def seed_needle() -> Needle:
    return Needle(SEED_LENGTH, SEED_E, SEED_R_OUT, SEED_R_IN)


@pytest.fixture
def seed_ei() -> float:
    return SEED_EI


@pytest.fixture(scope="module")
def app():
    """The experiment commands (simulate, check, evaluate, demo-chain) on a fresh click group."""
    import click

    from needlebend.cli import experiments as cli_experiments

    @click.group()
    def group():
        pass

    cli_experiments.register(group)
    return group
