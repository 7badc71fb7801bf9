"""Shared fixtures: the paper's 18 G brachytherapy needle (Rossa et al., §II-C)."""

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

#: Rossa et al. §II-C: E = 200 GPa, r_in = 0.5 mm, r_out = 0.635 mm. The paper's
#: K = 3.93 N·m/rad at n = 50 (eq. 9) corresponds to L = 200 mm.
PAPER_E = 200e9
PAPER_R_OUT = 0.635e-3
PAPER_R_IN = 0.5e-3
PAPER_LENGTH = 0.200
PAPER_I = math.pi * (PAPER_R_OUT**4 - PAPER_R_IN**4) / 4.0
PAPER_EI = PAPER_E * PAPER_I


@pytest.fixture
def paper_needle() -> Needle:
    return Needle(PAPER_LENGTH, PAPER_E, PAPER_R_OUT, PAPER_R_IN)


@pytest.fixture
def seed_ei() -> float:
    return PAPER_EI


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
