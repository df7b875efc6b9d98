"""Training of the wrapping networks (issue 5 item 3): ``musculax train-wrap``.

Data come from :func:`musculax.wrapping.data.generate_samples` on the default
training box. With that box only ~1 % (sphere) / ~7 % (cylinder) / ~0.5 %
(ellipsoid) of the samples wrap past the threshold, so the training set is
half plain samples (the paper's distribution: mostly straight paths, whose
target residual is zero) and half wrapped-only samples
(``keep_straight=False``), both with the ``l/L`` threshold. The loss is the
mean squared mass-point error in radii (ellipsoid: per axis, in semi-axes),
the units of the network's residual (see network.py), so every configuration
counts the same whatever its size.

Optimiser: Adam with a linear warm-up and cosine decay (optax). Minibatches
are drawn with ``jax.random`` from the seed; everything runs in float64 on
the CPU, so a run is bit-for-bit reproducible from its arguments.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm.auto import tqdm

from .data import generate_samples
from .network import NetConfig, WrapNet, apply, init, save


class Dataset(NamedTuple):
    origin: jax.Array      # (N, 3) m
    insertion: jax.Array   # (N, 3) m
    radius: jax.Array      # (N,) m; ellipsoid: (N, 3) semi-axes, m
    points: jax.Array      # (N, K, 3) m
    wrapped: np.ndarray    # (N,) bool (host)


def make_dataset(config: NetConfig, n: int, seed: int, wrapped_share: float = 0.5, progress: bool = True) -> Dataset:
    """``n`` samples: ``(1 − wrapped_share) n`` from the plain box, the rest wrapped-only; deterministic in ``seed``."""
    n_wrap = int(round(wrapped_share * n))
    kw = dict(radius_range=config.radius_range, origin_box=config.origin_box, insertion_box=config.insertion_box,
              K=config.K, threshold=config.threshold, progress=progress)
    parts = [generate_samples(config.surface, n - n_wrap, seed=2 * seed, **kw)]
    if n_wrap:
        parts.append(generate_samples(config.surface, n_wrap, seed=2 * seed + 1, keep_straight=False, **kw))
    cat = lambda f: np.concatenate([getattr(p, f) for p in parts])  # noqa: E731
    return Dataset(jnp.asarray(cat("origin")), jnp.asarray(cat("insertion")), jnp.asarray(cat("radius")),
                   jnp.asarray(cat("points")), cat("wrapped"))


def _sq_err(net: WrapNet, o, i, r, x):
    """Per-sample mean squared error of one configuration, in radii (dimensionless).

    Ellipsoid: ``r`` is the (3,) semi-axes and the error of each coordinate is divided by its own semi-axis.
    """
    return jnp.mean(((apply(net, o, i, r) - x) / r) ** 2)


def batch_loss(net: WrapNet, o, i, r, x):
    """Mean over a batch of :func:`_sq_err`; o, i (B, 3), r (B,) or (B, 3), x (B, K, 3)."""
    return jnp.mean(jax.vmap(_sq_err, (None, 0, 0, 0, 0))(net, o, i, r, x))


def point_errors(net: WrapNet, ds: Dataset, chunk: int = 8192) -> np.ndarray:
    """Euclidean mass-point errors (N, K) in surface units (m)."""
    f = jax.jit(jax.vmap(apply, (None, 0, 0, 0)))
    out = []
    for s in range(0, ds.radius.shape[0], chunk):
        sl = slice(s, s + chunk)
        out.append(np.linalg.norm(np.asarray(f(net, ds.origin[sl], ds.insertion[sl], ds.radius[sl])) - np.asarray(ds.points[sl]), axis=-1))
    return np.concatenate(out)


class TrainResult(NamedTuple):
    net: WrapNet
    loss: np.ndarray        # (steps,) training minibatch loss per step
    val_steps: np.ndarray   # (n_val,) steps at which the validation loss was taken
    val_loss: np.ndarray    # (n_val,) validation loss
    seconds: float          # wall time of the optimisation (data generation excluded)


def train(config: NetConfig, steps: int = 150_000, seed: int = 0, samples: int = 400_000, batch: int = 256,
          lr: float = 3e-3, chunk: int = 200, val_samples: int = 5000, progress: bool = True) -> TrainResult:
    """Train a network on fresh data; deterministic given all arguments (CPU, float64).

    Args:
      config: network and training-box description.
      steps: Adam steps (a multiple of ``chunk`` is used: rounded up).
      seed: seeds the data (train: seeds 2·seed, 2·seed+1; validation: a disjoint pair) and the init/minibatches.
      samples: training-set size. batch: minibatch size. lr: peak learning rate.
      chunk: steps per compiled ``lax.scan`` (and per progress-bar update / validation point).
    """
    n_chunks = max(1, -(-steps // chunk))
    train_ds = make_dataset(config, samples, seed, progress=progress)
    val_ds = make_dataset(config, val_samples, 10_000 + seed, progress=progress)
    key_init, key_batch = jax.random.split(jax.random.PRNGKey(seed))
    net = init(config, key_init)
    sched = optax.warmup_cosine_decay_schedule(0.0, lr, min(1000, n_chunks * chunk // 10), n_chunks * chunk, lr * 1e-3)
    opt = optax.adam(sched)
    state = opt.init(net)
    N = samples

    def step(carry, t):
        net, state = carry
        idx = jax.random.randint(jax.random.fold_in(key_batch, t), (batch,), 0, N)
        loss, g = jax.value_and_grad(batch_loss)(net, train_ds.origin[idx], train_ds.insertion[idx],
                                                 train_ds.radius[idx], train_ds.points[idx])
        upd, state = opt.update(g, state, net)
        return (optax.apply_updates(net, upd), state), loss

    @jax.jit
    def run_chunk(net, state, t0):
        (net, state), losses = jax.lax.scan(step, (net, state), t0 + jnp.arange(chunk))
        return net, state, losses

    val = jax.jit(batch_loss)
    losses, vsteps, vloss = [], [], []
    t_start = time.perf_counter()
    with tqdm(total=n_chunks * chunk, desc=f"train-wrap ({config.surface}, {config.layers} layers)",
              disable=not progress, unit="step") as bar:
        for c in range(n_chunks):
            net, state, l = run_chunk(net, state, c * chunk)
            losses.append(np.asarray(l))
            vsteps.append((c + 1) * chunk)
            vloss.append(float(val(net, val_ds.origin, val_ds.insertion, val_ds.radius, val_ds.points)))
            bar.set_postfix(loss=f"{float(losses[-1].mean()):.3e}", val=f"{vloss[-1]:.3e}")
            bar.update(chunk)
    return TrainResult(net, np.concatenate(losses), np.asarray(vsteps), np.asarray(vloss), time.perf_counter() - t_start)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="musculax train-wrap", description="Train a learned wrapping network (issue 5, METHOD §5.3).")
    p.add_argument("--surface", required=True, choices=["cylinder", "sphere", "ellipsoid"],
                   help="wrapping surface (ellipsoid: OpenSim's WrapEllipsoid, semi-axes each in the radius range)")
    p.add_argument("--layers", type=int, default=6, help="affine layers (default 6, as in the paper)")
    p.add_argument("--width", type=int, default=64, help="hidden units per layer (default 64)")
    p.add_argument("--threshold", type=float, default=0.01, help="discard wrapped samples with l/L below this (default 0.01)")
    p.add_argument("--steps", type=int, default=150_000, help="Adam steps (default 150000)")
    p.add_argument("--seed", type=int, default=0, help="seed for data, init and minibatches (default 0)")
    p.add_argument("--samples", type=int, default=400_000, help="training samples (default 400000)")
    p.add_argument("--batch", type=int, default=256, help="minibatch size (default 256)")
    p.add_argument("--lr", type=float, default=3e-3, help="peak learning rate (default 3e-3)")
    p.add_argument("--no-invariant", action="store_true", help="plain network on raw inputs (no scale/shift invariance)")
    p.add_argument("--out", default=None, help="output .npz (default <surface>.npz)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def main(argv=None) -> int:
    """``musculax train-wrap --surface cylinder|sphere|ellipsoid [--layers N] [--threshold F] [--steps N] [--seed S] [--out PATH]``."""
    a = _parser().parse_args(argv)
    for name in ("layers", "width", "steps", "samples", "batch"):
        if getattr(a, name) < (2 if name == "layers" else 1):
            print(f"musculax train-wrap: --{name} too small", file=sys.stderr)
            return 2
    if not 0.0 <= a.threshold < 1.0:
        print("musculax train-wrap: --threshold must lie in [0, 1)", file=sys.stderr)
        return 2
    cfg = NetConfig(surface=a.surface, layers=a.layers, width=a.width, invariant=not a.no_invariant, threshold=a.threshold)
    res = train(cfg, steps=a.steps, seed=a.seed, samples=a.samples, batch=a.batch, lr=a.lr, progress=not a.quiet)
    out = a.out or f"{a.surface}.npz"
    # meta holds only run arguments and results that are deterministic, so the file bytes are reproducible
    meta = {"steps": int(res.loss.size), "seed": a.seed, "samples": a.samples, "batch": a.batch, "lr": a.lr,
            "final_val_loss": float(res.val_loss[-1])}
    digest = save(res.net, out, meta)
    if not a.quiet:
        print(f"musculax train-wrap: wrote {out} (sha256 {digest}); validation loss {res.val_loss[-1]:.3e}; "
              f"{res.seconds:.1f} s training")
    return 0


if __name__ == "__main__":
    sys.exit(main())
