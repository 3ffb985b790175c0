#!/usr/bin/env python3
"""Multi-person pipeline latency: 6 people x 5 cameras, association + batched lifting + tracking per frame.

A synthetic scene (people walking straight lines across a 4.4 x 4.4 m room, bouncing off its walls, so
their paths cross; the calibrated detector error model of ``rumpl_ros.synth.noise`` on 5 distorted
cameras; detections shuffled per view) is generated first, then every frame goes through
``LiftingPipeline`` with ``multi_person=True`` and tracking on. Per frame it times:

  * ``association``: undistorting every view's keypoints into rays (``view_rays_many``, once per set
    and shared with the lifter) and ``MultiViewAssociator.associate`` on the cleaned detections;
  * ``lifting``: the one batched ``Lifter.lift_arrays`` call (all people of the frame);
  * ``tracking``: ``Tracker.update``;
  * ``total``: the whole ``LiftingPipeline.process`` call (cleaning included);
  * baseline ``triangulation``: the robust triangulation (undistort + rays + triangulate) of the same
    associated people, measured in the same run; ratios are against its percentile.

It also scores the run with ``rumpl_ros.evaluation.multi_person``: association F1, id switches,
AP / PCP / MPJPE of the lifter and of the triangulation of the same associations (AP with a person
that lacks a true joint counted as no hit, ``missing="fail"``; everyone is seen here, so it rarely matters).

    python bench/multi_person.py [--frames 200] [--threads 1] [--clock wall|cpu] [--model FILE.ts]

With ``--pair-costs`` it times only the association's pair costs instead, on the detection sets
of the soak scene (``rumpl_ros.bag.synthetic``, ``--cameras`` x ``--people``, e.g. 8 x 6):
``multi_association.pair_costs`` and its pair-cost step with the C kernel (``native.pair_costs``,
``preprocessing.select("native").pair_costs``) against the numpy reference (``select("numpy")``)
in the same run, the fastest of ``--rounds`` rounds over the sets, and checks that both give the
same costs:

    python bench/multi_person.py --pair-costs --cameras 8 --people 6 [--frames 40] [--rounds 7]

With ``--merges`` it times only the association's cluster merges instead, on the same sets:
``multi_association.associate_multi`` and its merge step with the C kernel (``native.clustering``,
``preprocessing.select("native").merge_clusters``) against the numpy reference
(``_merge_clusters``, ``select("numpy")``), everything else as ``select()``, in the same run, the
fastest of ``--rounds`` rounds over the sets (the merges on the ``(state, link)`` that
``_cluster`` built for each set, copied before the clock starts), and checks that both give the
same labels, arrays and associations:

    python bench/multi_person.py --merges --cameras 8 --people 6 [--frames 40] [--rounds 7]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import torch
from docs_block import Report, stamp, write_block

from rumpl_ros.evaluation.multi_person import (
    AssociationCounts,
    association_counts,
    average_precision,
    id_switches,
    match_people,
    pcp,
    person_scores,
)
from rumpl_ros.geometry import Camera, look_at_rotation, project_points_world
from rumpl_ros.model import preprocessing
from rumpl_ros.model.runtime import Lifter, PersonViews, views_to_arrays
from rumpl_ros.pipeline import lifting as lifting_module
from rumpl_ros.pipeline import multi_association
from rumpl_ros.pipeline.lifting import LiftingPipeline, PipelineConfig, SetRecord
from rumpl_ros.pipeline.tracking import TrackerConfig
from rumpl_ros.synth.noise import ErrorModelConfig, corrupt_keypoints
from rumpl_ros.synth.scene import Rig, place_person
from rumpl_ros.types import Detections2D

FPS = 30.0
HALF_ROOM_M = 2.2

#: A 1.75 m person facing +x, COCO-17 (x forward, y left, z up), metres; scaled per person.
_BODY_M = np.array([
    [0.09, 0.00, 1.64], [0.07, 0.035, 1.68], [0.07, -0.035, 1.68], [0.0, 0.08, 1.65], [0.0, -0.08, 1.65],
    [0.0, 0.20, 1.44], [0.0, -0.20, 1.44], [0.0, 0.23, 1.15], [0.0, -0.23, 1.15], [0.05, 0.24, 0.89],
    [0.05, -0.24, 0.89], [0.0, 0.10, 0.96], [0.0, -0.10, 0.96], [0.02, 0.11, 0.53], [0.02, -0.11, 0.53],
    [0.0, 0.11, 0.08], [0.0, -0.11, 0.08],
])


def _cameras(n: int, rng: np.random.Generator) -> list[Camera]:
    cams = []
    for i in range(n):
        az = 2 * np.pi * i / n + rng.uniform(-0.15, 0.15)
        eye = np.array([5.5 * np.cos(az), 5.5 * np.sin(az), rng.uniform(1.8, 2.8)])
        R = look_at_rotation(eye, np.array([0.0, 0.0, 1.0]))
        f = rng.uniform(850, 1000)
        K = np.array([[f, 0, 640], [0, f, 360], [0, 0, 1.0]])
        cams.append(Camera(f"cam{i}", K, np.array([-0.08, 0.01, 0, 0, 0]), (1280, 720), R=R, t=-R @ eye))
    return cams


def _walk(num_people: int, frames: int, rng: np.random.Generator) -> np.ndarray:
    """(T, P, 17, 3) people walking at 0.6-1.4 m/s, arms and legs swinging, bouncing off the walls."""
    pos = rng.uniform(-HALF_ROOM_M + 0.3, HALF_ROOM_M - 0.3, (num_people, 2))
    heading = rng.uniform(-np.pi, np.pi, num_people)
    vel = rng.uniform(0.6, 1.4, (num_people, 1)) * np.stack([np.cos(heading), np.sin(heading)], -1)
    scale = rng.uniform(0.9, 1.08, num_people)
    phase = rng.uniform(0, 2 * np.pi, num_people)
    out = np.empty((frames, num_people, 17, 3))
    for k in range(frames):
        pos = pos + vel / FPS
        for axis in range(2):
            hit = np.abs(pos[:, axis]) > HALF_ROOM_M
            vel[hit, axis] *= -1
            pos[:, axis] = np.clip(pos[:, axis], -HALF_ROOM_M, HALF_ROOM_M)
        body = np.repeat(_BODY_M[None], num_people, 0) * scale[:, None, None]
        swing = 0.25 * np.sin(phase + 2 * np.pi * 0.9 * k / FPS) * scale  # forward swing, metres
        body[:, [9, 16], 0] += swing[:, None]  # left wrist, right ankle forward
        body[:, [10, 15], 0] -= swing[:, None]
        body[:, [7, 14], 0] += 0.4 * swing[:, None]
        body[:, [8, 13], 0] -= 0.4 * swing[:, None]
        yaw = np.arctan2(vel[:, 1], vel[:, 0])
        out[k] = place_person(body, yaw, pos)
    return out


def _detect(cams: list[Camera], joints: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(P, V, 17, 2) detected pixels and (P, V, 17) confidence of (P, 17, 3) people."""
    p = joints.shape[0]
    proj = [project_points_world(c, joints) for c in cams]
    px = np.stack([q[0] for q in proj], 1)
    depth = np.stack([q[1] for q in proj], 1)

    def rep(x: np.ndarray) -> np.ndarray:
        return np.broadcast_to(x, (p, *x.shape)).copy()

    rig = Rig(K=rep(np.stack([c.K for c in cams])), R=rep(np.stack([c.R for c in cams])),
              t=rep(np.stack([c.t for c in cams])), image_wh=rep(np.array([c.image_size for c in cams], float)),
              view_mask=np.ones((p, len(cams)), dtype=bool))
    return corrupt_keypoints(rng, px, depth, rig.image_wh, rig.view_mask, joints, rig, ErrorModelConfig())


def _frames(cams: list[Camera], truth: np.ndarray, rng: np.random.Generator):
    """Per frame: camera -> Detections2D (shuffled) and the ground-truth groups (one dict per person)."""
    out = []
    for k, joints in enumerate(truth):
        px, conf = _detect(cams, joints, rng)
        views, groups = {}, [{} for _ in range(len(joints))]
        for v, cam in enumerate(cams):
            order = rng.permutation(len(joints))
            views[cam.name] = Detections2D(int(k * 1e9 / FPS), "", px[order, v], conf[order, v], camera=cam.name)
            for i, person in enumerate(order):
                if (conf[person, v] > 0).sum() >= 3:
                    groups[person][cam.name] = i
        out.append((views, [g for g in groups if len(g) >= 2]))
    return out


def _pct(x: list[float]) -> tuple[float, float]:
    a = np.asarray(x) * 1000.0
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def _pair_cost_bench(cameras: int, people: int, frames: int, seed: int, rounds: int, now) -> list[str]:
    """``--pair-costs``: the pair costs with the C kernel and with the numpy reference, in the same run."""
    from rumpl_ros.bag.synthetic import SyntheticBagConfig, synthesize_scene

    scene = synthesize_scene(SyntheticBagConfig(frames=frames, cameras=cameras, people=people, seed=seed))
    cams = {c.name: c for c in scene.cameras}
    sets = []
    for f in range(frames):
        views = {c.name: Detections2D(0, "", scene.people_pixels[f, v], scene.people_confidence[f, v],
                                      camera=c.name) for v, c in enumerate(scene.cameras)}
        rays = {name: multi_association.view_rays(cams[name], det) for name, det in views.items()}
        found = multi_association._gather_detections(views, cams, rays, 3, 0.1)
        if found is not None:
            cam_of = found[3][1]
            ia, ib = np.nonzero(np.triu(cam_of[:, None] != cam_of[None, :], k=1))
            sets.append((views, rays, (*found[3], ia, ib, 3, multi_association.COCO17_FLIP)))
    kinds = {"kernel": preprocessing.select("native"), "numpy": preprocessing.select("numpy")}
    select = preprocessing.select
    best: dict[tuple[str, str], float] = {}
    try:
        for _ in range(rounds):
            for kind, prep in kinds.items():
                preprocessing.select = lambda kind="auto", prep=prep: prep  # what pair_costs runs
                t0 = now()
                for views, rays, _ in sets:
                    multi_association.pair_costs(views, cams, rays=rays)
                t1 = now()
                for _, _, args in sets:
                    prep.pair_costs(*args)
                t2 = now()
                for key, t in (((kind, "pair_costs"), t1 - t0), ((kind, "step"), t2 - t1)):
                    best[key] = min(best.get(key, np.inf), t / len(sets))
    finally:
        preprocessing.select = select
    for _, _, args in sets:
        got, want = kinds["kernel"].pair_costs(*args, True), kinds["numpy"].pair_costs(*args, True)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    n = np.mean([len(s[2][1]) for s in sets])
    m = np.mean([len(s[2][4]) for s in sets])
    lines = [f"{people} people x {cameras} cameras (soak scene), {len(sets)} sets, {n:.0f} detections and {m:.0f} "
             f"pairs per set; fastest of {rounds} rounds; kernel and numpy costs identical",
             "| per set | kernel ms | numpy ms | kernel / numpy |\n|---|---|---|---|"]
    for part, label in (("pair_costs", "multi_association.pair_costs"), ("step", "pair-cost step (_pair_list_costs)")):
        k, r = best[("kernel", part)] * 1e3, best[("numpy", part)] * 1e3
        lines.append(f"| {label} | {k:.3f} | {r:.3f} | {k / r:.3f} ({r / k:.1f}x faster) |")
    return lines


def _merge_bench(cameras: int, people: int, frames: int, seed: int, rounds: int, now) -> list[str]:
    """``--merges``: the cluster merges with the C kernel and with the numpy reference, in the same run."""
    from rumpl_ros.bag.synthetic import SyntheticBagConfig, synthesize_scene

    scene = synthesize_scene(SyntheticBagConfig(frames=frames, cameras=cameras, people=people, seed=seed))
    cams = {c.name: c for c in scene.cameras}
    sets = [{c.name: Detections2D(0, "", scene.people_pixels[f, v], scene.people_confidence[f, v], camera=c.name)
             for v, c in enumerate(scene.cameras)} for f in range(frames)]
    kinds = {"kernel": preprocessing.select("native"), "numpy": preprocessing.select("numpy")}
    select = preprocessing.select
    inputs: list[tuple[np.ndarray, np.ndarray]] = []  # every (state, link) _cluster built, as built

    def spy(state: np.ndarray, link: np.ndarray) -> np.ndarray:
        inputs.append((state.copy(), link.copy()))
        return kinds["numpy"].merge_clusters(state, link)

    try:
        spying = select()._replace(merge_clusters=spy)
        preprocessing.select = lambda kind="auto": spying
        for views in sets:
            multi_association.associate_multi(views, cams)
        best: dict[tuple[str, str], float] = {}
        out: dict[str, list] = {}
        for _ in range(rounds):
            for kind, prep in kinds.items():
                swapped = select()._replace(merge_clusters=prep.merge_clusters)
                preprocessing.select = lambda kind="auto", prep=swapped: prep  # what associate_multi runs
                t0 = now()
                out[kind] = [multi_association.associate_multi(views, cams) for views in sets]
                t1 = now()
                copies = [(s.copy(), lk.copy()) for s, lk in inputs]
                t2 = now()
                for s, lk in copies:
                    prep.merge_clusters(s, lk)
                t3 = now()
                for key, t in (((kind, "associate"), t1 - t0), ((kind, "step"), t3 - t2)):
                    best[key] = min(best.get(key, np.inf), t / len(sets))
    finally:
        preprocessing.select = select
    assert out["kernel"] == out["numpy"]
    for state, link in inputs:
        got, want = (state.copy(), link.copy()), (state.copy(), link.copy())
        np.testing.assert_array_equal(kinds["kernel"].merge_clusters(*got), kinds["numpy"].merge_clusters(*want))
        assert got[0].tobytes() == want[0].tobytes() and got[1].tobytes() == want[1].tobytes()
    n = np.mean([len(lk) for _, lk in inputs])
    lines = [f"{people} people x {cameras} cameras (soak scene), {len(sets)} sets, {len(inputs) / len(sets):.2f} "
             f"clusterings of {n:.0f} detections per set; fastest of {rounds} rounds; kernel and numpy labels, "
             "arrays and associations identical",
             "| per set | kernel ms | numpy ms | kernel / numpy |\n|---|---|---|---|"]
    for part, label in (("associate", "multi_association.associate_multi"), ("step", "merge step (_merge_clusters)")):
        k, r = best[("kernel", part)] * 1e3, best[("numpy", part)] * 1e3
        lines.append(f"| {label} | {k:.3f} | {r:.3f} | {k / r:.3f} ({r / k:.1f}x faster) |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--people", type=int, default=6)
    ap.add_argument("--cameras", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (2 can collapse on a loaded 2-core machine)")
    ap.add_argument("--warmup", type=int, default=10, help="leading frames left out of the timings")
    ap.add_argument("--model", default=None, help="TorchScript model (default: the shipped one)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="wall: elapsed time (the latency, if the machine is otherwise idle); cpu: this process's "
                         "CPU time (all its threads), steadier on a machine other jobs load; with --threads 1 "
                         "an estimate of the latency on an idle core")
    ap.add_argument("--write-docs", nargs="+", default=[], metavar="FILE",
                    help="fill the <!-- multi_person:begin --> ... <!-- multi_person:end --> block of these files")
    ap.add_argument("--pair-costs", action="store_true",
                    help="time only the association's pair costs, C kernel against numpy (see above)")
    ap.add_argument("--merges", action="store_true",
                    help="time only the association's cluster merges, C kernel against numpy (see above)")
    ap.add_argument("--rounds", type=int, default=7,
                    help="--pair-costs, --merges: timing rounds (the fastest is reported)")
    args = ap.parse_args()
    now = time.perf_counter if args.clock == "wall" else time.process_time
    if args.pair_costs or args.merges:
        report = Report()
        report(stamp("python bench/multi_person.py " + " ".join(sys.argv[1:])))
        report()
        bench = _pair_cost_bench if args.pair_costs else _merge_bench
        for line in bench(args.cameras, args.people, args.frames, args.seed, args.rounds, now):
            report(line)
        return 0
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    cams = _cameras(args.cameras, rng)
    truth = _walk(args.people, args.frames, rng)
    data = _frames(cams, truth, rng)

    lifter = Lifter(args.model, threads=args.threads)
    lifter.warmup()
    config = PipelineConfig(multi_person=True, tracking=TrackerConfig())
    cameras = {c.name: c for c in cams}
    pipe = LiftingPipeline(lifter, cameras, config)
    assert pipe.associator is not None and pipe.tracker is not None
    times: dict[str, list[float]] = {"association": [], "lifting": [], "tracking": [], "total": []}
    clock = {"rays": 0.0, "lift": 0.0}
    seen: dict[str, list] = {"assocs": [], "records": []}
    rays_fn, associate, lift, update = (lifting_module.view_rays_many, pipe.associator.associate,
                                        lifter.lift_arrays, pipe.tracker.update)

    def timed_rays(cams, dets, batch):
        t0 = now()
        out = rays_fn(cams, dets, batch)
        clock["rays"] += now() - t0
        return out

    def timed_associate(views, rays=None):
        t0 = now()
        out = associate(views, rays)
        times["association"].append(clock["rays"] + now() - t0)
        seen["assocs"].append(out)
        return out

    def timed_lift(arrays, world_to_lifter=None):
        t0 = now()
        out = lift(arrays, world_to_lifter)
        clock["lift"] = now() - t0
        return out

    def timed_update(stamp_ns, skeletons, *rest):
        t0 = now()
        out = update(stamp_ns, skeletons, *rest)
        times["tracking"].append(now() - t0)
        return out

    lifting_module.view_rays_many = timed_rays
    pipe.associator.associate = timed_associate
    lifter.lift_arrays = timed_lift
    pipe.tracker.update = timed_update
    pipe.observer = seen["records"].append
    results = []
    for k, (views, _) in enumerate(data):
        clock["rays"] = clock["lift"] = 0.0
        t0 = now()
        results.append(pipe.process(int(k * 1e9 / FPS), views))
        times["total"].append(now() - t0)
        times["lifting"].append(clock["lift"])  # 0 in a frame without people: one sample per frame
    lifting_module.view_rays_many = rays_fn
    tri_times = []
    for rec in seen["records"]:
        rec: SetRecord
        persons = [PersonViews([cameras[c] for c in sorted(g)],
                               np.stack([rec.views[c].pixels[g[c]] for c in sorted(g)]),
                               np.stack([rec.views[c].confidence[g[c]] for c in sorted(g)])) for g in rec.members]
        t0 = now()
        if persons:
            preprocessing.select().build_inputs(*views_to_arrays(persons))
        tri_times.append(now() - t0)

    w = args.warmup
    base50, base99 = _pct(tri_times[w:])
    report = Report()
    report(stamp("python bench/multi_person.py " + " ".join(sys.argv[1:])))
    report()
    report(f"{args.people} people x {args.cameras} cameras, {args.frames} frames ({w} warm-up frames not timed), "
          f"torch threads={args.threads}, {args.clock} clock")
    report("| stage | p50 ms | p99 ms | p50 / triangulation | p99 / triangulation |\n|---|---|---|---|---|")
    report(f"| triangulation (baseline) | {base50:.2f} | {base99:.2f} | 1.00x | 1.00x |")
    for name, t in times.items():
        p50, p99 = _pct(t[w:])
        report(f"| {name} | {p50:.2f} | {p99:.2f} | {p50 / base50:.1f}x | {p99 / base99:.1f}x |")

    counts = AssociationCounts()
    for (_, gt_groups), assocs in zip(data, seen["assocs"], strict=True):
        counts += association_counts([a.members for a in assocs], gt_groups)
    preds = [np.array([s.joints_world_m for s in f.skeletons]).reshape(-1, 17, 3) for f in results]
    tris = [np.array([s.triangulated_world_m for s in f.skeletons]).reshape(-1, 17, 3) for f in results]
    scores = [person_scores(np.array([s.confidence for s in f.skeletons]).reshape(-1, 17),
                            np.array([s.valid for s in f.skeletons]).reshape(-1, 17)) for f in results]
    ids = [[s.person_id for s in f.skeletons] for f in results]
    gt = list(truth)
    sw = id_switches(preds, ids, gt, [range(args.people)] * len(gt))
    report(f"\nassociation: precision {counts.precision:.3f}, recall {counts.recall:.3f}, F1 {counts.f1:.3f}")
    report(f"id switches: {sw.switches} over {sw.matched_person_frames} matched person-frames "
          f"({sw.per_1000:.2f} per 1,000)")
    for name, poses in (("lifter", preds), ("triangulation", tris)):
        apv = average_precision(poses, scores, gt, missing="fail")
        mp = np.concatenate([match_people(p, g).mpjpe_mm for p, g in zip(poses, gt, strict=True)])
        report(f"{name}: " + ", ".join(f"{k.upper()} {v:.1f}" for k, v in apv.items())
              + f", PCP {pcp(poses, gt):.1f}, per-person MPJPE {np.mean(mp):.1f} mm")
    if args.write_docs:
        write_block(args.write_docs, "multi_person", report.lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
