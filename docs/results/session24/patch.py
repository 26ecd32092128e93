"""Apply a discrepancy-kernel variant: VARIANT = base | kind:length[:std]."""
import agents.estimator as est
from agents.estimation.kernels import kernel

def apply(variant: str) -> None:
    if variant == "base":
        return
    parts = variant.split(":")
    kind, length = parts[0], float(parts[1])
    std = float(parts[2]) if len(parts) > 2 else None
    def _posterior(m, X, y, w, hyper, prior, box, grid, levels):
        K = kernel(m.kind, X, X, hyper.signal_var, hyper.length)
        if m.discrepancy_std_db > 0.0:
            s = std if std is not None else m.discrepancy_std_db
            K += kernel(kind, X, X, s**2, length)
        K[est.np.diag_indices(len(y))] += hyper.noise_var / w
        return est.ap_posterior(X, y, est.DenseNoise(K), box, prior, grid=grid, levels=levels)
    est._posterior = _posterior
