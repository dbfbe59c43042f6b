"""Study of seed 002: Trianni, Nolfi & Dorigo 2006, "Hole avoidance: experiments in
coordinated motion on rough terrain" (§2-3, Fig. 2a, Table 1).

evolution (§2)
    ``scenarios/hole_avoidance.toml`` through the one run loop (``evolution/``): the
    paper's GA (mu = 100 genotypes, the lambda = 20 best x 5 offspring, 8-bit weights in
    [-10, 10], bit flips with probability 2/L, no elitism), M = 5 epochs of T_e1 = 150 +
    T_e2 = 200 cycles, F_e = (F_e1 + F_e2) / 2, 100 generations, 4 s-bots rigidly linked
    in a line in the 3 m arena with four 60 cm holes that are geometry (MJX floor boxes
    over a drop: s-bots hang from their links and fall by physics); 10 replications
    ("We replicated the evolutionary experiment 10 times") run together.
post-evaluation (§3, Table 1)
    "the best individuals of the last generation of each replication", "averaged over
    100 epochs": the scenario's ``[post]`` (episodes = 100, genome = "last": the best of
    the last generation, not the best ever) into ``evolution/post.jsonl``; epochs from
    the seed + 1, never seen in evolution, the same for every genome. ``posteval.{md,png}``
    show them beside Table 1's range.
exploration bound (§3, footnote 4)
    ``exploration_bound.json``: the most zones a centroid path of 3 m (0.15 m/s for
    T_e2) can visit from the arena centre without crossing a hole or the border
    (:func:`exploration_bound`): 12 of 25 (F_x <= 0.48) with free turns, 10 (0.40)
    when turning in place costs its time. So F_e <= (1 + 0.48) / 2 = 0.74 with the
    paper's "25 square zones", below footnote 4's "theoretical maximum" of 1.
generalization (§4, Fig. 3)
    ``scenarios/hole_avoidance_generalization.toml``: the best post-evaluated controller
    in the arena without holes (star of 8), with walls, with cylindrical obstacles and
    flexible links (star of 8), and as a flexible chain of 8 among the holes; falls,
    the centroid's path and the zones visited per condition, every trajectory drawn
    (``generalization.{jsonl,md,png}``). The paper shows pictures only: no claims.

Claims: Table 1's ten means (their range, and the best one), Fig. 2a's "the average
fitness value of the best individuals reaches the 80% of the theoretical maximum" (the
best of the last generation, over its 5 epochs), and §3's over-estimation ("the average
performance of every controller is lower than the average value achieved at the last
generation", as the ratio of a genome's 100-epoch mean to its 5-epoch fitness in
evolution < 1). What the paper leaves
unstated and the task assumes (what a fall is, which zones count as visited, the
ground sensors' noise, the wheel speed on our wheel radius) is listed in
:mod:`evojax_swarm.tasks.hole_avoidance`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
from pathlib import Path

import numpy as np

from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm import experiment
from evojax_swarm.config import ConfigError
from evojax_swarm.io.report import markdown_table
from evojax_swarm.studies.coordinated_motion import record_trials
from evojax_swarm.studies.runner import load_study_scenario, run_scenario
from evojax_swarm.studies.swarmbot_common import (
    EVOLUTION,
    conditions_to_run,
    figure,
    read_jsonl,
    read_last_generation,
    read_post,
    write_jsonl,
    write_posteval_table,
)

__all__ = ["STUDY", "CLAIMS", "TABLE_1", "run", "measure", "exploration_bound", "generalize"]

SCENARIO = "hole_avoidance"
GENERALIZATION = "hole_avoidance_generalization"

#: Table 1: "Mean performance of the best individuals for each replication of the experiment,
#: averaged over 100 epochs" (replications 1-10; the best, 7, in bold)
TABLE_1 = (0.6640, 0.6541, 0.6502, 0.6079, 0.5835, 0.6376, 0.6866, 0.6397, 0.6640, 0.6458)

CLAIMS: tuple[Claim, ...] = (
    Claim(id="002.table1_posteval", source="Table 1",
          statement="the best individual of each of the 10 replications, post-evaluated over 100 epochs: means "
                    "0.5835-0.6866 (their mean 0.6433)",
          quantity="mean F_e over 100 epochs, per replication's best genome",
          paper=round(float(np.mean(TABLE_1)), 4), paper_range=(min(TABLE_1), max(TABLE_1))),
    Claim(id="002.table1_best", source="Table 1",
          statement="the best evolved individual (replication 7): 0.6866 over 100 epochs",
          quantity="F_e per epoch of the post-evaluated genome with the best mean, 100 epochs",
          paper=max(TABLE_1)),
    Claim(id="002.fig2a_best_fitness", source="§3, Fig. 2a",
          statement="the average fitness value of the best individuals reaches the 80% of the theoretical maximum",
          quantity="fitness of the best genome of the last generation (its 5 epochs; maximum 1), per replication",
          paper=0.8),
    Claim(id="002.posteval_below_evolution", source="§3",
          statement="the average performance of every controller is lower than the average value achieved at the "
                    "last generation (5 epochs over-estimate the best individual's fitness)",
          quantity="post-evaluated mean over the same genome's fitness in evolution, per replication",
          test="less", threshold=1.0),
)  # fmt: skip


@functools.lru_cache(maxsize=None)
def _vertex_graph(arena_size: float, hole_size: float, hole_offset: float, zone_size: float):
    """:func:`exploration_bound`'s graph for one arena: the admissible vertices of the zone grid (the
    centre first), for each the straight moves to the others that cross no hole or border, with
    length, heading and the zones they touch, and the zones the centre touches."""
    half, n = arena_size / 2, int(round(arena_size / zone_size))
    holes = [(sx * hole_offset, sy * hole_offset) for sx in (-1, 1) for sy in (-1, 1)] if hole_size > 0 else []

    def admissible(x, y, eps=1e-9):  # elementwise over arrays of points
        ok = (np.abs(x) <= half + eps) & (np.abs(y) <= half + eps)
        for hx, hy in holes:
            ok = ok & ~((np.abs(x - hx) < hole_size / 2 - eps) & (np.abs(y - hy) < hole_size / 2 - eps))
        return ok

    def samples(p, q):  # points every 5 mm along the segment, ends included
        t = np.linspace(0.0, 1.0, max(2, int(math.dist(p, q) / 0.005) + 1))
        return p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])

    def touched(x, y, eps=1e-6):  # the zones the sampled segment touches, lines and vertices included
        fx, fy = (x + half) / zone_size, (y + half) / zone_size
        ii = [np.floor(fx + eps), np.floor(fx - eps)]
        jj = [np.floor(fy + eps), np.floor(fy - eps)]
        cells = np.concatenate([np.stack([i, j], 1) for i in ii for j in jj]).astype(int)
        cells = cells[np.all((cells >= 0) & (cells < n), axis=1)]
        return frozenset(map(tuple, np.unique(cells, axis=0).tolist()))

    points = [(0.0, 0.0)] + [(-half + zone_size * i, -half + zone_size * j) for i in range(n + 1) for j in range(n + 1)]
    points = [p for k, p in enumerate(points) if admissible(*p) and p not in points[:k]]
    moves = {a: [] for a in range(len(points))}
    for a, p in enumerate(points):
        for b, q in enumerate(points):
            if a == b:
                continue
            x, y = samples(p, q)
            if np.all(admissible(x, y)):
                moves[a].append((b, math.dist(p, q), math.atan2(q[1] - p[1], q[0] - p[0]), touched(x, y)))
    return points, moves, touched(*samples((0.0, 0.0), (0.0, 0.0)))


def exploration_bound(
    arena_size: float = 3.0,
    hole_size: float = 0.6,
    hole_offset: float = 0.6,
    zone_size: float = 0.6,
    path_length: float = 3.0,
    turn_radius: float = 0.0,
) -> dict:
    """The most zones a swarm-bot centroid can visit in e2 without falling, and its path.

    The centroid starts at the arena centre and moves at most ``path_length`` (the
    paper's 0.15 m/s for T_e2 = 200 cycles of 100 ms: 3 m); it may not cross a hole or
    the border (a rigid chain tips once its centroid is over the edge, see
    tests/test_terrain.py) but may run along their edges, touching the zones behind
    them. A point on a zone line touches the zones on both sides, a grid vertex four,
    so the best paths run between grid vertices: a depth-first search over polylines
    through the vertices of the zone grid. ``turn_radius`` > 0 charges a turn of angle
    a as a path of a x turn_radius (a chain turning in place at top speed, its end
    s-bots ``turn_radius`` from the centroid). An upper bound on F_x = zones / n_zones:
    a real chain also needs room to turn and its first heading is random.
    """
    n = int(round(arena_size / zone_size))
    points, moves, start = _vertex_graph(float(arena_size), float(hole_size), float(hole_offset), float(zone_size))
    best = {"zones": 0, "path": []}

    def dfs(node, used, zones, heading, path):
        if len(zones) > best["zones"]:
            best.update(zones=len(zones), path=list(path))
        for b, d, h, z in moves[node]:
            turn = 0.0 if heading is None else abs(math.remainder(h - heading, 2 * math.pi)) * turn_radius
            if used + d + turn > path_length + 1e-9 or z <= zones:
                continue
            dfs(b, used + d + turn, zones | z, h, path + [b])

    dfs(0, 0.0, start, None, [0])
    return {"zones": best["zones"], "n_zones": n * n, "f_x": best["zones"] / (n * n), "path_length": path_length,
            "turn_radius": turn_radius, "path": [[round(c, 4) for c in points[i]] for i in best["path"]]}


def write_exploration_bound(out: Path, task) -> list[dict]:
    """``exploration_bound.json``: the bound for the task's arena, with free turns and with
    turns in place (end s-bots 1.5 link spacings from the centroid)."""
    length = task.max_wheel_speed * task.geometry.wheel_radius * task.e2_steps * task.control_dt
    spacing = 2 * task.geometry.turret_radius + task.link_gap
    radius = (task.n_agents - 1) / 2 * spacing if task.formation == "line" else 0.0
    rows = [exploration_bound(task.arena_size, task.hole_size, task.hole_offset, task.zone_size, length, r)
            for r in (0.0, radius)]  # fmt: skip
    (out / "exploration_bound.json").write_text(json.dumps(rows, indent=1) + "\n")
    return rows


def _condition_task(base, fields: dict, e2_steps: int):
    """The evolution's task with a condition's fields, e2 only (one e1 cycle: the test
    starts at the arena centre)."""
    try:
        return dataclasses.replace(base, e1_steps=1, e2_steps=e2_steps, **fields)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"generalization condition {fields}: {e}") from None


def generalize(out_dir: Path, base_task, theta: np.ndarray, conditions: dict[str, dict], run: list[str],
               n_trials: int, e2_steps: int, seed: int, progress=print, resume: bool = False) -> list[dict]:
    """§4: ``theta`` in each condition of ``run`` over ``n_trials`` trials of ``e2_steps``
    cycles from the arena centre: falls, the centroid's path length until the fall (or
    the end) and the zones visited. Writes ``generalization.{jsonl,md,png}`` after every
    condition; with ``resume`` the conditions already there for this controller are kept."""
    out_dir = Path(out_dir)
    records = [r for r in read_jsonl(out_dir / "generalization.jsonl")
               if resume and np.allclose(r.get("genome", []), theta, atol=1e-6) and r.get("e2_steps") == e2_steps]
    todo, paths = conditions_to_run(out_dir, run, conditions, records, resume, progress)
    paths_file = out_dir / "generalization_paths.npz"
    for name in todo:
        task = _condition_task(base_task, conditions[name], e2_steps)
        t = time.perf_counter()
        fitness, comps, traj = record_trials(task, theta, n_trials, seed)
        wall = time.perf_counter() - t
        centre = traj["centre"][:, 1:]  # after the one e1 cycle: f[n_trials, e2_steps, 2]
        alive = np.asarray(comps["survival"]).reshape(-1) > 0.5
        # After a fall the world is frozen: the path ends there.
        path = np.sum(np.linalg.norm(np.diff(centre, axis=1), axis=-1), axis=1)
        zones = np.asarray(comps["zones"]).reshape(-1)
        rec = {"condition": name, "n_trials": n_trials, "e2_steps": e2_steps, "falls": int(np.sum(~alive)),
               "path_m_mean": float(np.mean(path)), "path_m_std": float(np.std(path)),
               "zones_mean": float(np.mean(zones)), "zones_std": float(np.std(zones)), "wall_s": wall,
               "fields": conditions[name], "genome": np.asarray(theta, np.float64).tolist()}  # fmt: skip
        records.append(rec)
        paths[f"{name}/centre"] = centre.astype(np.float32)
        paths[f"{name}/alive"] = alive
        order = {c: i for i, c in enumerate(run)}
        records.sort(key=lambda r: order.get(r["condition"], len(order)))
        write_jsonl(out_dir / "generalization.jsonl", records)
        np.savez(paths_file, **paths)
        progress(f"generalization: {name}: {rec['falls']} falls in {n_trials} trials, path "
                 f"{rec['path_m_mean']:.2f} m, {rec['zones_mean']:.1f} zones, {wall:.0f} s")  # fmt: skip
        _write_generalization(out_dir, records, paths, base_task)
    return records


def _write_generalization(out_dir: Path, records: list[dict], paths: dict, base_task) -> None:
    from matplotlib import patches

    rows = [[r["condition"], f"{r['falls']} / {r['n_trials']}", f"{r['path_m_mean']:.2f} ± {r['path_m_std']:.2f}",
             f"{r['zones_mean']:.1f} ± {r['zones_std']:.1f}"] for r in records]  # fmt: skip
    text = (f"# Generalization (§4, Fig. 3): the best controller, {records[0]['n_trials']} trials of "
            f"{records[0]['e2_steps']} cycles from the arena centre\n\n"
            + markdown_table(["condition", "falls", "centroid path (m)", "zones visited"], rows)
            + "\nThe paper shows these as pictures without numbers; trajectories in generalization.png.\n")
    (out_dir / "generalization.md").write_text(text)
    fig, axes = figure(len(records), width=3.2, height=3.4)
    for ax, r in zip(axes, records):
        fields = r["fields"]
        a = base_task.arena_size / 2
        ax.add_patch(patches.Rectangle((-a, -a), 2 * a, 2 * a, fc="0.93", ec="0.5"))
        h, o = fields.get("hole_size", base_task.hole_size) / 2, base_task.hole_offset
        if h > 0:
            for sx in (-1, 1):
                for sy in (-1, 1):
                    ax.add_patch(patches.Rectangle((sx * o - h, sy * o - h), 2 * h, 2 * h, fc="k"))
        for x, y, rad in fields.get("obstacles", ()):
            ax.add_patch(patches.Circle((x, y), rad, fc="0.55"))
        if fields.get("walls"):
            ax.add_patch(patches.Rectangle((-a, -a), 2 * a, 2 * a, fill=False, ec="0.3", lw=3))
        centre, alive = paths.get(f"{r['condition']}/centre"), paths.get(f"{r['condition']}/alive")
        for c, ok in zip(centre if centre is not None else [], alive if alive is not None else []):
            ax.plot(c[:, 0], c[:, 1], lw=0.7, color="tab:blue" if ok else "tab:red")
            if not ok:
                ax.plot(c[-1, 0], c[-1, 1], "x", color="tab:red", ms=4)
        ax.set_xlim(-a - 0.3, a + 0.3)
        ax.set_ylim(-a - 0.3, a + 0.3)
        ax.set_aspect("equal")
        ax.set_title(f"{r['condition']}\n{r['falls']}/{r['n_trials']} falls", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(out_dir / "generalization.png", dpi=120, bbox_inches="tight")  # the two-line titles


def _split_overrides(ctx: StudyContext) -> tuple[StudyContext, StudyContext]:
    mine = tuple(o for o in ctx.overrides if o.strip().startswith("experiment."))
    rest = tuple(o for o in ctx.overrides if o not in mine)
    return dataclasses.replace(ctx, overrides=rest), dataclasses.replace(ctx, overrides=mine, replications=None)


def run(ctx: StudyContext) -> None:
    out = ctx.out_dir
    ctx, generalization_ctx = _split_overrides(ctx)
    run_scenario(ctx, SCENARIO, sub=EVOLUTION)
    task = experiment.build(load_study_scenario(ctx, SCENARIO)).task  # cached models: no new compile
    for row in write_exploration_bound(out, task):
        ctx.progress(f"exploration bound (turns charged at {row['turn_radius']:.3f} m): {row['zones']} of "
                     f"{row['n_zones']} zones, F_x <= {row['f_x']:.2f}")
    post = read_post(out)
    if post is None:
        return
    write_posteval_table(out, post, CLAIMS[0].spread, "10 controllers, Table 1", SCENARIO)
    best = int(np.argmax(post.means))
    theta = np.atleast_2d(np.load(out / EVOLUTION / "post_genome.npy"))[best]
    np.save(out / "best_controller.npy", theta)
    ctx.progress(f"post-evaluation: the best controller is replication {best} ({post.means[best]:.3f})")
    params = load_study_scenario(generalization_ctx, GENERALIZATION)["experiment"]
    if params["run"]:
        generalize(out, task, theta, params["conditions"], list(params["run"]), params["n_trials"],
                   params["e2_steps"], params["trial_seed"], progress=ctx.progress, resume=ctx.resume)  # fmt: skip


def measure(out_dir: Path) -> dict[str, Sample]:
    """The claims from ``evolution/post.jsonl`` and ``evolution/metrics.jsonl`` (or a
    committed run's ``posteval.jsonl``, ``posteval_fitness.npy`` and ``evolution.jsonl``)."""
    out_dir = Path(out_dir)
    samples: dict[str, Sample] = {}
    post = read_post(out_dir)
    if post is not None:
        samples["002.table1_posteval"] = Sample(post.means, "replications", note=f"{post.n_trials} epochs each")
        best = int(np.argmax(post.means))
        if post.trials is not None:
            samples["002.table1_best"] = Sample(post.trials[best], "epochs", note=f"replication {best}")
        if post.during_evolution is not None:
            samples["002.posteval_below_evolution"] = Sample(post.means / post.during_evolution, "replications")
    last = read_last_generation(out_dir)
    if "fitness_best" in last:
        gen = int(np.max(last["generation"]))
        samples["002.fig2a_best_fitness"] = Sample(last["fitness_best"], "replications", note=f"generation {gen}")
    return samples


STUDY = register_study(Study(
    name="hole_avoidance",
    seed="002",
    title="Hole avoidance by a swarm-bot of four linked s-bots: evolution and post-evaluation (Table 1)",
    paper="Trianni, Nolfi & Dorigo 2006",
    claims=CLAIMS,
    scenarios=(SCENARIO, GENERALIZATION),
    replications="10 evolutions (paper, default: the paper's \"replicated ... 10 times\"); 2 (quick)",
    post_evaluation="each replication's best of the last generation over 100 fresh epochs ([post] of the scenario, "
                    "epochs from seed + 1); the best of them in the generalization conditions of §4",
    outputs=("evolution/ (a run directory of the one run loop)", "posteval.md", "posteval.png",
             "best_controller.npy", "exploration_bound.json", "generalization.{jsonl,md,png}"),
    profiles={
        "quick": Profile("CI-sized: 2 replications x 2 generations of 2 + 2-cycle epochs (one physics step a "
                         "cycle), 2 post-evaluation epochs; its cost is the MJX compiles", replications=2),
        "default": Profile("the paper's protocol: 10 replications x 100 generations, 100 post-evaluation epochs "
                           "(a GPU)", replications=10),
        "paper": Profile("the paper's protocol, as default", replications=10),
    },
    run=run,
    measure=measure,
))  # fmt: skip
