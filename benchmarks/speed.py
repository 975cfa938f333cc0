"""Speed of torch_esn against peer libraries, measured in one process.

    python benchmarks/speed.py                 # every section, writes docs/performance.md
    python benchmarks/speed.py --only harvest  # some sections (harvest, instances, fit,
                                               # gates, envs); --only may repeat

Needs the ``bench`` extra (reservoirpy, resdag); `make bench` installs it. Every peer is
run at the same size, density, leak rate and sequence length as torch_esn; each figure is
the best of ``--repeats`` runs. Ratios > 1 mean torch_esn is faster.
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from torch_esn import Readout, Reservoir, sparse_random

warnings.filterwarnings("ignore")
PAGE = Path(__file__).resolve().parents[1] / "docs" / "performance.md"
DENSITY, LEAK, RADIUS = 0.1, 0.3, 0.9
BEGIN, END = "<!-- speed:begin -->", "<!-- speed:end -->"


def best_time(run: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def reservoirpy_reservoir(n: int, seed: int):
    from reservoirpy.nodes import Reservoir as RpyReservoir

    node = RpyReservoir(
        units=n, lr=LEAK, sr=RADIUS, rc_connectivity=DENSITY, input_connectivity=1.0, seed=seed
    )
    node.run(np.zeros((2, 1)))  # initialise outside the timed region
    return node


def resdag_layer(n: int, seed: int, sparse: bool):
    from resdag.layers import ESNLayer

    def topology(size, **_):
        return sparse_random(size, size, DENSITY, generator=torch.Generator().manual_seed(seed))

    return ESNLayer(
        reservoir_size=n,
        feedback_size=1,
        spectral_radius=RADIUS,
        leak_rate=LEAK,
        recurrent_initializer=topology,
        sparse=sparse,
        seed=seed,
    )


# ---------------------------------------------------------------------------- sections
def harvest(repeats: int, steps: int) -> list[str]:
    """B = 1 state harvest, steps/s."""
    rows = [
        f"### Harvest, B = 1, T = {steps:,}, density {DENSITY}, leak {LEAK} (steps/s)",
        "",
        "| N | torch_esn f32 | torch_esn f64 | ReservoirPy (f64) | ResDAG (f32) "
        "| vs faster peer (f32 / f64) | target |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    u64 = torch.randn(1, steps, 1, dtype=torch.float64)
    for n in (100, 400, 1000):
        ours = {}
        for dtype in (torch.float32, torch.float64):
            res = Reservoir(
                1, n, density=DENSITY, leak_rate=LEAK, spectral_radius=RADIUS, seed=0, dtype=dtype
            )
            u = u64.to(dtype)
            with torch.no_grad():
                ours[dtype] = steps / best_time(lambda res=res, u=u: res(u), repeats)
        rpy = reservoirpy_reservoir(n, 0)
        x = u64[0].numpy()
        rpy_rate = steps / best_time(lambda rpy=rpy, x=x: rpy.run(x), repeats)
        resdag_rate = 0.0
        for sparse in (False, True):
            layer = resdag_layer(n, 0, sparse)
            u = u64.float()
            with torch.no_grad():
                rate = steps / best_time(lambda layer=layer, u=u: layer(u), repeats)
            resdag_rate = max(resdag_rate, rate)
        peer = max(rpy_rate, resdag_rate)
        target = "≥ 1.5×" if n < 1000 else "≥ 1.0×"
        rows.append(
            f"| {n} | {ours[torch.float32]:,.0f} | {ours[torch.float64]:,.0f} | {rpy_rate:,.0f} "
            f"| {resdag_rate:,.0f} | {ours[torch.float32] / peer:.2f}× / "
            f"{ours[torch.float64] / peer:.2f}× | {target} |"
        )
        print(rows[-1], flush=True)
    rows += ["", "ResDAG: the faster of its dense and CSR (`sparse=True`) layers.", ""]
    return rows


def instances(repeats: int, steps: int, count: int = 150, n: int = 100) -> list[str]:
    """E independent reservoirs in one module against peers run one after another."""
    u = torch.randn(count, steps, 1, dtype=torch.float64)
    res = Reservoir(
        1, n, density=DENSITY, leak_rate=LEAK, spectral_radius=RADIUS, instances=count, seed=0
    )
    u32 = u.float()
    with torch.no_grad():
        ours = count * steps / best_time(lambda: res(u32), repeats)
    nodes = [reservoirpy_reservoir(n, e) for e in range(count)]
    xs = [u[e].numpy() for e in range(count)]
    rpy = count * steps / best_time(lambda: [nd.run(x) for nd, x in zip(nodes, xs, strict=True)], 1)
    layers = [resdag_layer(n, e, False) for e in range(count)]
    with torch.no_grad():
        resdag = (
            count
            * steps
            / best_time(lambda: [layer(u32[e : e + 1]) for e, layer in enumerate(layers)], 1)
        )
    rows = [
        f"### E = {count} independent reservoirs, N = {n}, T = {steps:,} (reservoir-steps/s)",
        "",
        "| torch_esn (one module, f32) | ReservoirPy, one after another | ResDAG, one after "
        "another | vs ReservoirPy | vs ResDAG | target |",
        "| --- | --- | --- | --- | --- | --- |",
        f"| {ours:,.0f} | {rpy:,.0f} | {resdag:,.0f} | {ours / rpy:.1f}× | "
        f"{ours / resdag:.1f}× | ≥ 10× ReservoirPy |",
        "",
    ]
    print(rows[-2], flush=True)
    return rows


def fit(repeats: int, steps: int, n: int = 1000, ridge: float = 1e-6) -> list[str]:
    """Closed-form readout fit on harvested states, against ReservoirPy's Ridge."""
    from reservoirpy.nodes import Ridge

    res = Reservoir(
        1, n, density=DENSITY, leak_rate=LEAK, spectral_radius=RADIUS, seed=0, dtype=torch.float64
    )
    u = torch.randn(1, steps, 1, dtype=torch.float64)
    with torch.no_grad():
        states, _ = res(u)
    target = torch.roll(u, 1, dims=1)  # a delay-1 recall target: well conditioned
    z, y = states[0], target[0]
    readout = Readout(n, 1, dtype=torch.float64)
    ours = best_time(lambda: readout.fit(z, y, ridge=ridge), repeats)
    z_np, y_np = z.numpy(), y.numpy()
    peer = Ridge(ridge=ridge)
    theirs = best_time(lambda: peer.fit(z_np, y_np), repeats)
    ours_w = readout.weight[0, 0].detach().numpy()
    their_w = np.asarray(peer.Wout)[:, 0]
    relative = np.abs(ours_w - their_w).max() / np.abs(their_w).max()
    rows = [
        f"### Readout fit, N = {n}, T = {steps:,}, ridge {ridge} (seconds)",
        "",
        "| torch_esn Readout.fit | ReservoirPy Ridge.fit | speed ratio | max weight "
        "difference (relative) | target |",
        "| --- | --- | --- | --- | --- |",
        f"| {ours:.3f} | {theirs:.3f} | {theirs / ours:.2f}× | {relative:.1e} | ≥ 1.0×, ≤ 1e-6 |",
        "",
    ]
    print(rows[-2], flush=True)
    return rows


def gates(repeats: int, steps: int, count: int = 30, n: int = 200, k: int = 8) -> list[str]:
    """Fitting K-means and diagonal-GMM gates for E instances at once against scikit-learn
    fitted once per instance, on echo states of E different reservoirs; the full-covariance
    GMM on the states of 20-unit reservoirs (at N = 200 each of sklearn's EM iterations
    costs 16 GFLOP an instance)."""
    from sklearn.cluster import KMeans
    from sklearn.mixture import GaussianMixture

    from torch_esn import GaussianMixtureGate, KMeansGate

    rows_per_instance = 50_000
    res = Reservoir(
        1, n, density=DENSITY, leak_rate=LEAK, spectral_radius=RADIUS, instances=count, seed=0
    )
    with torch.no_grad():
        v, _ = res(torch.randn(count, rows_per_instance, 1))
    arrays = [v[e].numpy() for e in range(count)]
    small = Reservoir(
        1, 20, density=0.5, leak_rate=LEAK, spectral_radius=RADIUS, instances=count, seed=0
    )
    with torch.no_grad():
        w, _ = small(torch.randn(count, rows_per_instance, 1))
    small_arrays = [w[e].numpy() for e in range(count)]
    cases = [
        (
            "K-means",
            lambda: KMeansGate(k, n, instances=count, seed=0).fit(v),
            lambda: [KMeans(k, n_init=1, random_state=e).fit(a) for e, a in enumerate(arrays)],
        ),
        (
            "GMM diag",
            lambda: GaussianMixtureGate(k, n, covariance="diag", instances=count, seed=0).fit(v),
            lambda: [
                GaussianMixture(k, covariance_type="diag", random_state=e).fit(a)
                for e, a in enumerate(arrays)
            ],
        ),
        (
            "GMM full, 20 units",
            lambda: GaussianMixtureGate(k, 20, covariance="full", instances=count, seed=0).fit(w),
            lambda: [
                GaussianMixture(k, covariance_type="full", random_state=e).fit(a)
                for e, a in enumerate(small_arrays)
            ],
        ),
    ]
    out = [
        f"### Gate fit, K = {k}, {rows_per_instance:,} × {n} echo states per instance, "
        f"E = {count} instances (seconds)",
        "",
        "| gate | torch_esn, all instances at once | scikit-learn, once per instance "
        "| speed ratio | target |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name, ours, theirs in cases:
        t_ours = best_time(ours, 1)
        t_theirs = best_time(theirs, 1)
        out.append(f"| {name} | {t_ours:.1f} | {t_theirs:.1f} | {t_theirs / t_ours:.2f}× | ≥ 1× |")
        print(out[-1], flush=True)
    return [*out, ""]


def envs(repeats: int, steps: int) -> list[str]:
    """Environment steps/s at B = 1 and B = 1024 against Gymnasium's single environment and
    SyncVectorEnv at the same B (random actions, no resets inside the timed loop)."""
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    from rl.envs import Acrobot, ModifiedMountainCar, MountainCar

    cases = [
        ("Mountain Car", MountainCar, "MountainCar-v0", "≥ 100×"),
        ("Modified Mountain Car", ModifiedMountainCar, "MountainCar-v0", "—"),
        ("Acrobot", Acrobot, "Acrobot-v1", "≥ 20×"),
    ]
    out = [
        "### Environments (steps/s; Gymnasium peer in brackets)",
        "",
        "| environment | torch_esn B = 1 | Gymnasium env | torch_esn B = 1024 | SyncVectorEnv "
        "B = 1024 | ratio at 1024 | target |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, env_class, peer_id, target in cases:
        rates = {}
        for batch, count in ((1, min(steps, 5000)), (1024, 200)):
            env = env_class(batch, seed=0, max_steps=None)
            actions = torch.randint(0, 3, (count, batch))
            rates[batch] = (
                batch
                * count
                / best_time(
                    lambda env=env, actions=actions: [env.step(a) for a in actions], repeats
                )
            )
        single = gym.make(peer_id).unwrapped
        single.reset(seed=0)
        acts = np.random.default_rng(0).integers(0, 3, 5000)
        single_rate = 5000 / best_time(
            lambda single=single, acts=acts: [single.step(int(a)) for a in acts], repeats
        )
        vec = gym.make_vec(
            peer_id,
            num_envs=1024,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED},
        )
        vec.reset(seed=0)
        vacts = np.random.default_rng(0).integers(0, 3, (50, 1024))
        vec_rate = (
            1024 * 50 / best_time(lambda vec=vec, vacts=vacts: [vec.step(a) for a in vacts], 1)
        )
        out.append(
            f"| {name} | {rates[1]:,.0f} | {single_rate:,.0f} ({peer_id}) | {rates[1024]:,.0f} "
            f"| {vec_rate:,.0f} | {rates[1024] / vec_rate:.0f}× | {target} |"
        )
        print(out[-1], flush=True)
    return [*out, "", "Modified Mountain Car has no Gymnasium twin; MountainCar-v0 stands in.", ""]


SECTIONS = {
    "harvest": harvest,
    "instances": instances,
    "fit": fit,
    "gates": gates,
    "envs": envs,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=sorted(SECTIONS), action="append")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--instance-steps", type=int, default=2_000)
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    torch.manual_seed(0)
    header = [
        BEGIN,
        "## Speed against the peers",
        "",
        f"Written by `python benchmarks/speed.py` on {time.strftime('%Y-%m-%d')}: "
        f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} threads, "
        f"torch {torch.__version__}, Python {platform.python_version()}.",
        "",
    ]
    rows = []
    for name in args.only or list(SECTIONS):
        print(f"== {name}", flush=True)
        if name == "instances":
            rows += SECTIONS[name](args.repeats, args.instance_steps)
        else:
            rows += SECTIONS[name](args.repeats, args.steps)
    if not args.no_write:
        write_section("\n".join([*header, *rows, END]))
        print(f"wrote {PAGE}")


def write_section(section: str) -> None:
    """Replace the speed section of the performance guide, keeping everything else."""
    text = PAGE.read_text() if PAGE.exists() else "# Performance\n\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + section + rest.split(END, 1)[1]
    else:
        text = text.rstrip() + "\n\n" + section + "\n"
    PAGE.write_text(text)


if __name__ == "__main__":
    main()
