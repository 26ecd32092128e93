"""Shared fixtures of the agent tests."""

from __future__ import annotations

import inspect
from collections.abc import Callable

import pytest

from agents import estimator

# A modelled worker CPU per sample of a job (about what one residual model costs here, RESULTS 8):
# tests of the real-time refit schedule must not depend on how busy the machine is (a loaded CI
# machine's hyperthreads made the measured costs several times these, and the schedule rightly
# refitted less).
MODEL_HYPER_MS_PER_SAMPLE = 0.8
MODEL_POST_MS_PER_SAMPLE = 0.25


def _modelled_timed(fn: Callable[..., object], *args: object) -> tuple[object, float]:
    """``estimator._timed`` with a cost that depends only on the job: its kind and its samples."""
    bound = inspect.signature(fn).bind(*args).arguments
    per_sample = MODEL_HYPER_MS_PER_SAMPLE if bound.get("refit_hyper", True) else MODEL_POST_MS_PER_SAMPLE
    return fn(*args), per_sample * len(bound["X"])


@pytest.fixture
def modelled_cpu(monkeypatch: pytest.MonkeyPatch) -> None:
    """Real-time refit jobs cost a modelled CPU time, not the measured one."""
    monkeypatch.setattr(estimator, "_timed", _modelled_timed)
