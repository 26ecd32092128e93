"""Shared fixtures of the agent tests."""

from __future__ import annotations

import inspect
from collections.abc import Callable

import pytest

from agents import estimator

# A modelled worker CPU of a job: a fixed part (a hyperparameter refit's restarts) plus a part per
# sample, about what one AP costs here (RESULTS 8; FIRST_FIT_MS_ESTIMATE). Tests of the real-time
# refit schedule must not depend on how busy the machine is: on a loaded CI machine a first fit
# took 126 ms, and the schedule rightly refitted less than the test asked for.
MODEL_HYPER_MS = 40.0
MODEL_HYPER_MS_PER_SAMPLE = 0.8
MODEL_POST_MS_PER_SAMPLE = 0.25


def _modelled_timed(fn: Callable[..., object], *args: object) -> tuple[object, float]:
    """``estimator._timed`` with a cost that depends only on the job: its kind and its samples."""
    bound = inspect.signature(fn).bind(*args).arguments
    n = len(bound["X"])
    if bound.get("refit_hyper", True):
        return fn(*args), MODEL_HYPER_MS + MODEL_HYPER_MS_PER_SAMPLE * n
    return fn(*args), MODEL_POST_MS_PER_SAMPLE * n


@pytest.fixture
def modelled_cpu(monkeypatch: pytest.MonkeyPatch) -> None:
    """Real-time refit jobs cost a modelled CPU time, not the measured one."""
    monkeypatch.setattr(estimator, "_timed", _modelled_timed)
