"""A discrepancy-kernel variant: VARIANT = base (the committed code) | kind:length (e.g. rbf:1.5,
the session-23 smooth term). The estimator reads both constants when it builds a posterior."""
import agents.estimator as est


def apply(variant: str) -> None:
    if variant == "base":
        return
    kind, length = variant.split(":")
    est.DISCREPANCY_KERNEL = kind
    est.DISCREPANCY_LENGTH_M = float(length)
