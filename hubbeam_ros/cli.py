"""``hubbeam``: the command line over the layers (thin: parse, call, print)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

__all__ = ["main"]


def _cmd_model(args: argparse.Namespace) -> int:
    from .rig import load_rig, mode_table

    doc = mode_table(load_rig(args.rig), args.modes)
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(f"hub-beam model, {args.modes} modes per beam; total hub inertia {doc['hub_inertia_total']:.4f} kg m^2")
    titles = {
        "hub_free": "hub free",
        "hub_spring": f"hub on its presliding spring (k_p = {doc['presliding_stiffness']:.0f} N m/rad)",
        "hub_clamped": "hub clamped",
    }
    for key, title in titles.items():
        print(f"\n{title}:")
        print(f"  {'Hz':>9} {'zeta':>7}  turns hub  controllable  observable by")
        for m in doc[key]:
            obs = ", ".join(k for k, v in m["observable"].items() if v) or "-"
            print(
                f"  {m['hz']:9.4f} {m['damping_ratio']:7.4f}  {'yes' if m['turns_hub'] else 'no':>9}"
                f"  {'yes' if m['controllable'] else 'no':>12}  {obs}"
            )
    return 0


def _parse_sets(items: Sequence[str]) -> dict[str, dict[str, object]]:
    """``--set NODE.PARAM=VALUE`` (VALUE as YAML: 1.5, true, text) into per-node overrides."""
    import yaml

    out: dict[str, dict[str, object]] = {}
    for item in items:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ValueError(f"--set wants NODE.PARAM=VALUE (e.g. fine_controller.design_model=nominal), got {item!r}")
        key, val = item.split("=", 1)
        node, param = key.split(".", 1)
        out.setdefault(node, {})[param] = yaml.safe_load(val)
    return out


def _graph_params(path: str | None) -> dict[str, dict[str, object]]:
    """``--params FILE``: a ROS 2 parameter file for several nodes of the graph (``hubbeam tune`` writes one)."""
    if not path:
        return {}
    from .nodes.graph import graph_nodes
    from .parameters import load_graph_params

    return load_graph_params(path, [n.name for n in graph_nodes(simulated=True)])


def _cmd_tune(args: argparse.Namespace) -> int:
    import shlex
    from pathlib import Path

    from .runtime.tune import load_setup, scenarios_from_bag, table, tune
    from .parameters import write_graph_params

    if args.model and not args.from_bag:
        raise ValueError("--model goes with --from-bag BAG (the scenarios are built about that bag's run)")
    extra = scenarios_from_bag(args.from_bag, args.model) if args.from_bag else None
    setup = load_setup(args.scenarios, extra=extra)
    if args.budget:
        setup.budget = tuple(args.budget)
    n = (1 + sum(setup.budget)) * len(setup.train) + 2 * len(setup.held_out)
    if not args.quiet:
        print(f"tune: {len(setup.knobs)} knobs, {len(setup.train)} train and {len(setup.held_out)} held-out scenarios, "
              f"{n} runs", file=sys.stderr, flush=True)

    def progress(msg: str) -> None:
        print(f"\rtune: {msg}   ", end="", file=sys.stderr, flush=True)

    doc = tune(setup, workers=args.workers, cluster=args.cluster, seed=args.seed, progress=None if args.quiet else progress)
    if not args.quiet:
        print(file=sys.stderr)
    doc["command"] = "hubbeam " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2, default=str))
    if args.params:
        s = doc["train"]["after"]
        write_graph_params(args.params, doc["chosen"], header=(
            f"hubbeam tune: {doc['command']}\n"
            f"train mean cost {doc['train']['before']['cost']:.2f} -> {s['cost']:.2f}"
            + (f"; held-out {doc['held_out']['before']['cost']:.2f} -> {doc['held_out']['after']['cost']:.2f}" if doc["held_out"] else "")
            + "\nLoad with: hubbeam sim --params FILE, or ros2 run hubbeam_ros NODE --ros-args --params-file FILE"))
    if not args.quiet:
        print(f"engine           {doc['engine']}: {doc['runs']} runs in {doc['wall_s']:.1f} s")
        for k in doc["knobs"]:
            print(f"  {k['key']:40s} {k['start']!s:>12} -> {k['chosen']:.6g}")
        print(table(doc))
        if doc["chosen_is_start"]:
            print("no candidate beat the starting parameters on the train scenarios: the start is kept")
        if args.params:
            print(f"parameters       {args.params}")
    return 0


def _cmd_sim(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .rig import load_rig
    from .runtime.sim import print_progress, run_sim
    from .nodes.messages import trigger_request

    from .launch_support import loop_timing_overrides, merge_overrides

    out = Path(args.out)
    overrides = merge_overrides(loop_timing_overrides(args.loop_latency), _graph_params(args.params), _parse_sets(args.set))
    res = run_sim(
        seed=args.seed, duration=args.duration, initial_angle=args.initial_angle, plant=args.plant,
        out=out, storage=args.storage, compression=args.compression, overwrite=args.overwrite, node_overrides=overrides,
        progress=None if args.quiet else print_progress, profile=args.profile,
        transport=args.transport, faults=args.fault,
        calls=[(float(t), "supervisor", "excite", trigger_request()) for t in args.excite],
    )
    s = res.summary
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(s | ({"callback_cost_us": res.stats} if args.profile else {}), indent=2))
    if args.plot:
        from .plots import plot_spot

        rig = load_rig()
        plot_spot(res.t, res.spot, res.timeline, args.plot, capture_radius=rig.capture_radius,
                  fine_bound=rig.fine_bound, title=f"hubbeam sim: seed {args.seed}, start {s['initial_angle']:+.3f} rad")
    if not args.quiet:
        print("phase timeline:")
        for e in s["phase_timeline"]:
            print(f"  {e['t']:8.3f} s  {e['phase']:7s} {e['detail']}")
        fmt = lambda v, scale=1.0, unit="s": "never" if v is None else f"{v * scale:.3f} {unit}"
        print(f"captured at      {fmt(s['captured_at'])}")
        print(f"in spec from     {fmt(s['in_spec_at'])}")
        print(f"hold RMS / max   {s['hold_rms_m'] * 1e6:.2f} / {s['hold_max_m'] * 1e6:.2f} um (last {load_rig().hold_window:.0f} s)")
        print(f"final phase      {s['final_phase']}")
        print(f"bag              {out}  ({s['messages']} messages; {s['realtime_ratio']} x real time)")
        if "transport" in s:
            tt = s["transport"]["totals"]
            print(f"transport        {tt['deliveries']} deliveries: {tt['delivered']} delivered, {tt['dropped']} dropped, "
                  f"{tt['stale']} stale, {tt['in_flight']} in flight at the end (per topic in the JSON)")
        for c in s.get("calls", []):
            print(f"call             {c['t']:.3f} s {c['node']}/{c['service']}: {c['answer']}")
        if args.json:
            print(f"summary          {args.json}")
        if args.plot:
            print(f"plot             {args.plot}")
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .gap.identify import format_identification, identify_bags
    from .rig import load_rig

    rig = load_rig()
    doc = identify_bags(args.bags, rig)
    print(format_identification(doc))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2))
        print(f"json: {args.json}")
    if args.plot:
        from .plots import plot_identification

        plot_identification(doc, args.plot, psd_distance=rig.D, encoder_resolution=rig.encoder_resolution)
        print(f"plot: {args.plot}")
    return 0


def _cmd_diagnose(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .gap import diagnose, recording_from_bag, save_model, write_report

    def progress(msg: str) -> None:
        print(f"diagnose: {msg}", file=sys.stderr, flush=True)

    fit = recording_from_bag(args.real_bag, namespace=args.namespace)
    vals = [recording_from_bag(v, namespace=args.namespace) for v in args.validate]
    ident = None
    if args.experiment:
        from .gap.identify import identify_bags
        from .rig import load_rig

        ident = identify_bags(args.experiment, load_rig(), keep_points=False)
        if not args.quiet:
            progress(f"identification experiment ({len(args.experiment)} bag(s)): {ident['psd_scale']['reason']}")
    d = diagnose(fit, vals, progress=None if args.quiet else progress, identification=ident)
    doc = d.to_json()
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2))
    if args.report:
        path = write_report(d, args.report)
        if not args.quiet:
            progress(f"report {path}")
    if args.save_model:
        save_model(d, args.save_model)
        if not args.quiet:
            progress(f"model {args.save_model}")
    v = doc["verdict"]
    print(f"verdict: {v['effect']}  ({v['reason']})")
    print(f"gap (floor units, withheld data): {v['gap_before']:.3f} -> {v['gap_after']:.3f}  (floor {v['floor']:.3f}, shrink {v['shrink']:.1%})")
    if v.get("params"):
        sig = v.get("param_sigma", {})
        iv = v.get("param_interval_95") or {}
        print("fitted: " + ", ".join(f"{k} = {x:.5g}" + (f" +/- {sig[k]:.2g}" if sig.get(k) else "")
                                     + (f" (95 % [{iv[k][0]:.4g}, {iv[k][1]:.4g}])" if iv.get(k) else "")
                                     for k, x in v["params"].items()))
    print("ranking (withheld gap): " + ", ".join(f"{r['effect']} {r['gap_after']:.3f}" for r in doc["ranking"]))
    return 0


def _cmd_gap_benchmark(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .gap.benchmark import HELD_OUT_SEED, HELD_OUT_SEED_2, format_report, run_benchmark

    def progress(msg: str) -> None:
        print(f"gap-benchmark: {msg}", file=sys.stderr, flush=True)

    labels = tuple(x.strip() for x in args.labels.split(",") if x.strip()) if args.labels else None
    if args.held_out and args.seed is not None:
        raise SystemExit("gap-benchmark: --held-out fixes the seeds; give --held-out or --seed, not both")
    seed = HELD_OUT_SEED if args.held_out else (args.seed or 0)
    summary = run_benchmark(cases=args.cases, seed=seed, out=args.out, duration=args.duration, progress=progress,
                            labels=labels)
    held = seed in (HELD_OUT_SEED, HELD_OUT_SEED_2)  # the second set is run with --seed 990000
    summary["seeds"] = (f"held out ({seed} to {seed + args.cases - 1}, fixed in gap/benchmark.py before they were run)"
                        if held else f"{seed} to {seed + args.cases - 1} (development seeds)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=2))
    print(format_report(summary))
    return 0


def _cmd_resim(args: argparse.Namespace) -> int:
    import json

    from .runtime.resim import resim
    from .runtime.sim import print_progress

    if args.noise_draws < 0 or args.workers < 1:
        raise ValueError("--noise-draws must be >= 0 and --workers >= 1")
    doc = resim(args.bag, model=args.model, sets=_parse_sets(args.set), out=args.out, overwrite=args.overwrite,
                plot=args.plot, progress=None if args.quiet else print_progress, noise_draws=args.noise_draws,
                workers=args.workers, structure=args.structure)
    if args.json:
        from pathlib import Path

        Path(args.json).write_text(json.dumps(doc, indent=2))
    if not args.quiet:
        f = lambda v, s=1.0, u="": "never" if v is None else f"{v * s:.3f}{u}"  # noqa: E731
        print(f"resim of {args.bag} on the {doc['model']} model, {doc['structure']} beams (start {doc['start']['initial_angle']:+.4f} rad, "
              f"{doc['start']['duration']:.1f} s)")
        print(f"{'':22s} {'recorded':>12s} {'re-simulated':>14s}   (PSD readings)")
        for k, s, u in (("captured_at", 1, " s"), ("in_spec_at", 1, " s"), ("hold_rms_m", 1e6, " um"), ("hold_max_m", 1e6, " um")):
            print(f"{k:22s} {f(doc['recorded'][k], s, u):>12s} {f(doc['resimulated'][k], s, u):>14s}")
        d = doc["trace_rms_difference_m"]
        print(f"spot traces differ by {f(d, 1e6, ' um')} RMS over {doc['trace_compared_samples']} samples on the PSD")
        nd = doc.get("noise_draws")
        if nd:
            print(f"over {nd['n']} more sensor-noise draws on the model (min / median / max; draws below the recorded run):")
            for k, s, u in (("in_spec_at", 1, " s"), ("hold_rms_m", 1e6, " um"), ("hold_max_m", 1e6, " um")):
                e = nd[k]
                never = f", {e['never']} never" if e["never"] else ""
                below = "" if e["below_recorded"] is None else f"; {e['below_recorded']} of {nd['n']} below the recorded"
                print(f"  {k:20s} {f(e['min'], s, u)} / {f(e['median'], s, u)} / {f(e['max'], s, u)}{never}{below}")
        print(f"bag {doc['out']}" + (f"; plot {args.plot}" if args.plot else ""))
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from .runtime.replay import replay

    sets = _parse_sets(args.set)
    other = set(sets) - {args.node}
    if other:
        raise ValueError(f"--set names node(s) {', '.join(sorted(other))}, but only '{args.node}' is replayed")
    res = replay(args.bag, args.node, sets.get(args.node, {}), namespace=args.namespace, out=args.out,
                 overwrite=args.overwrite)
    doc = res.as_dict()
    if args.json:
        from pathlib import Path

        Path(args.json).write_text(json.dumps(doc, indent=2))
    print(f"replayed {sum(res.inputs.values())} recorded messages into '{args.node}'"
          f" ({', '.join(f'{t}: {n}' for t, n in res.inputs.items())})")
    for t, e in res.outputs.items():
        if t == "_missing_inputs":
            print(f"  not in the bag (not fed): {', '.join(e['topics'])}")
            continue
        line = f"  {t}: {e['replayed']} replayed"
        if "recorded" in e:
            line += f", {e['recorded']} recorded"
        if "compared" in e:
            line += f"; voltage difference RMS {e['voltage_rms_diff']:.4g} V, max {e['voltage_max_diff']:.4g} V over {e['compared']} samples"
        print(line)
    if args.out:
        print(f"bag with the inputs and the replayed outputs (under /replay): {args.out}")
    return 0


def _cmd_urdf(args: argparse.Namespace) -> int:
    from .rig import load_rig
    from .rig.urdf import urdf_from_rig

    text = urdf_from_rig(load_rig(args.rig))
    if args.out:
        from pathlib import Path

        Path(args.out).write_text(text)
    else:
        print(text, end="")
    return 0


def _cmd_security_policy(args: argparse.Namespace) -> int:
    from .security import policy_xml

    text = policy_xml(args.namespace)
    if args.out:
        from pathlib import Path

        Path(args.out).write_text(text)
    else:
        print(text, end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hubbeam", description="Hub-beam pointing rig: model, simulation, diagnosis.")
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("model", help="print the model's modes (hub free, on its spring, clamped)")
    m.add_argument("--json", action="store_true", help="print the JSON document")
    m.add_argument("--modes", type=int, default=2, help="cantilever modes per beam (default 2, the nominal model)")
    m.add_argument("--rig", default=None, help="rig YAML (default config/rig.yaml)")
    m.set_defaults(func=_cmd_model)

    u = sub.add_parser("urdf", help="print the rig's URDF (generated from config/rig.yaml)")
    u.add_argument("--rig", default=None, help="rig YAML (default config/rig.yaml)")
    u.add_argument("--out", default=None, metavar="FILE", help="write it to FILE")
    u.set_defaults(func=_cmd_urdf)

    sp = sub.add_parser("security-policy", help="print the graph's SROS2 policy (only the supervisor publishes motor/cmd)")
    sp.add_argument("--namespace", default="/hubbeam", help="the graph's namespace (default /hubbeam)")
    sp.add_argument("--out", default=None, metavar="FILE", help="write it to FILE (config/sros2/policy.xml is /hubbeam's)")
    sp.set_defaults(func=_cmd_security_policy)

    s = sub.add_parser("sim", help="run the whole node graph on the embedded runtime and record a bag")
    s.add_argument("--seed", type=int, default=0, help="seed of the plant stand-in and the sensor noise (default 0)")
    s.add_argument("--duration", type=float, default=30.0, help="simulated seconds (default 30)")
    s.add_argument("--initial-angle", type=float, default=None, help="hub angle at start, rad (default: config/plant_sim.yaml)")
    s.add_argument("--plant", default=None, metavar="MODULE:FACTORY", help="plant plug-in replacing the built-in stand-in")
    s.add_argument("--out", default="bags/sim", metavar="BAGDIR", help="bag directory to write (default bags/sim)")
    s.add_argument("--json", default=None, metavar="FILE", help="write the run summary as JSON")
    s.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)")
    s.add_argument("--compression", choices=("zstd",), default=None, help="MCAP chunk compression (default none, as ros2 bag record)")
    s.add_argument("--overwrite", action="store_true", help="replace an existing bag at --out")
    s.add_argument("--plot", default=None, metavar="PNG", help="save a plot of |spot| (log scale, with the 10 mm and 50 um bounds)")
    s.add_argument("--params", default=None, metavar="FILE",
                   help="a ROS 2 parameter file for several nodes (hubbeam tune --params writes one); --set wins over it")
    s.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="override a node parameter (repeatable)")
    s.add_argument("--profile", action="store_true", help="measure each node callback's CPU cost (in the JSON)")
    s.add_argument("--quiet", action="store_true", help="print nothing but errors")
    s.add_argument("--transport", default=None, metavar="FILE_OR_SPEC",
                   help="run through a seeded transport model (latency, drops, clock offsets, timer jitter): a YAML "
                        "file or a spec like 'seed=1; topic * latency=uniform(0.3ms,1.5ms) drop=0.01; node * jitter=0.2ms' "
                        "(hubbeam_ros/runtime/transport.py); its counts go in the JSON under 'transport'")
    s.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="inject a fault (repeatable): drop:TOPIC:P, delay:TOPIC:MS, nan:TOPIC:T0:T1, block:psd:T0:T1, "
                        "stale:TOPIC:T0:T1, kill:NODE:T, kick:T:IMPULSE (N m s); times in s of rig time "
                        "(hubbeam_ros/runtime/faults.py); what each did goes in the JSON under 'faults'")
    s.add_argument("--loop-latency", type=float, default=0.0, metavar="S",
                   help="the loop's latency designed in, s (with --transport: the amplifier writes sample t_k's command "
                        "at t_k + S and the coarse stage is designed for S; default 0: commands written as they arrive, "
                        "the coarse stage's configured loop_latency)")
    s.add_argument("--excite", action="append", type=float, default=[], metavar="T",
                   help="call the supervisor's excite at rig time T s (repeatable): the identification experiment, "
                        "which starts once the spot is held (hubbeam_ros/control/experiment.py); read its bag with "
                        "hubbeam identify")
    s.set_defaults(func=_cmd_sim)

    idf = sub.add_parser("identify", help="the PSD scale (tilt) and the presliding stiffness a bag pins down, "
                                          "with intervals (the identification experiment's bag: hubbeam sim --excite)")
    idf.add_argument("bags", nargs="+", metavar="BAG", help="bags of the same rig (the scale is pooled over them)")
    idf.add_argument("--json", default=None, metavar="FILE", help="write the estimates and what they rest on")
    idf.add_argument("--plot", default=None, metavar="PNG", help="plot the edge residuals and the probe's loop")
    idf.set_defaults(func=_cmd_identify)

    r = sub.add_parser("replay", help="feed a bag's recorded inputs through a node with other parameters (offline tuning)")
    r.add_argument("bag", help="rosbag2 directory (MCAP or sqlite3)")
    r.add_argument("--node", required=True, help="node to replay, e.g. fine_controller")
    r.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="parameter override (repeatable)")
    r.add_argument("--namespace", default=None, help="namespace of the bag's topics (default: detected)")
    r.add_argument("--out", default=None, metavar="BAGDIR", help="write inputs and replayed outputs to a new bag")
    r.add_argument("--overwrite", action="store_true", help="replace an existing bag at --out")
    r.add_argument("--json", default=None, metavar="FILE", help="write the comparison as JSON")
    r.set_defaults(func=_cmd_replay)

    rs = sub.add_parser("resim", help="re-simulate a bag's run closed loop on a model, with other parameters")
    rs.add_argument("bag", help="the recorded run (a hubbeam sim or ros2 bag record bag)")
    rs.add_argument("--model", default=None, metavar="FILE",
                    help="the rig model: a hubbeam diagnose --save-model file (default: the nominal model)")
    rs.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="a node parameter (repeatable)")
    rs.add_argument("--out", default="bags/resim", metavar="BAGDIR", help="the re-simulated bag (default bags/resim)")
    rs.add_argument("--overwrite", action="store_true", help="replace an existing bag at --out")
    rs.add_argument("--plot", default=None, metavar="PNG", help="plot the recorded and re-simulated spot")
    rs.add_argument("--json", default=None, metavar="FILE", help="write the comparison as JSON")
    rs.add_argument("--structure", choices=("converged", "fitted"), default="converged",
                    help="the model's beams: converged (default: 8 modes, exact line of sight, the datasheet's rig) "
                    "or fitted (the 2 modes the effect was fitted on)")
    rs.add_argument("--noise-draws", type=int, default=0, metavar="N",
                    help="re-simulate N more times with other sensor-noise seeds: each score's spread on the model")
    rs.add_argument("--workers", type=int, default=1, metavar="N", help="processes for the noise draws (default 1)")
    rs.add_argument("--quiet", action="store_true")
    rs.set_defaults(func=_cmd_resim)

    tn = sub.add_parser("tune", help="search gains and thresholds against scenarios (closed loop), write a parameter file")
    tn.add_argument("--scenarios", default=None, metavar="FILE", help="scenario file (examples/tune_scenarios.yaml)")
    tn.add_argument("--from-bag", default=None, metavar="BAG", help="add scenarios about this bag's run (start angle, length)")
    tn.add_argument("--model", default=None, metavar="FILE", help="with --from-bag: the hubbeam diagnose --save-model file to run them on")
    tn.add_argument("--params", default=None, metavar="OUT.yaml", help="write the chosen parameters (ROS 2 parameter file)")
    tn.add_argument("--workers", type=int, default=1, help="parallel runs on this machine (default 1)")
    tn.add_argument("--cluster", default=None, metavar="ADDRESS",
                    help="run on a Dask distributed scheduler (tcp://host:8786), or 'local' for a LocalCluster of --workers")
    tn.add_argument("--budget", type=int, nargs=2, default=None, metavar=("N1", "N2"),
                    help="candidates: N1 in the hypercube, N2 refined about the best (default: the file's, else 12 6)")
    tn.add_argument("--seed", type=int, default=0, help="seed of the search's hypercubes (default 0)")
    tn.add_argument("--json", default=None, metavar="FILE", help="write every candidate and run as JSON")
    tn.add_argument("--quiet", action="store_true")
    tn.set_defaults(func=_cmd_tune)

    dg = sub.add_parser("diagnose", help="locate the sim-to-real gap in a bag, name the effect, measure the shrink")
    dg.add_argument("real_bag", metavar="REAL_BAG", help="bag to diagnose (the candidates are fitted on it)")
    dg.add_argument("--validate", action="append", default=[], metavar="BAG", help="validation bag of the same rig (repeatable)")
    dg.add_argument("--json", default=None, metavar="FILE", help="write the diagnosis document (contract keys)")
    dg.add_argument("--report", default=None, metavar="DIR", help="write a Markdown report with PNG plots")
    dg.add_argument("--save-model", default=None, metavar="FILE", help="write the nominal model plus the winning effect (YAML)")
    dg.add_argument("--experiment", action="append", default=[], metavar="BAG",
                    help="a bag of the identification experiment (hubbeam sim --excite, the supervisor's excite "
                         "service; repeatable): a PSD tilt its rests pin down joins the verdict")
    dg.add_argument("--namespace", default="/hubbeam", help="topic namespace (default /hubbeam)")
    dg.add_argument("--quiet", action="store_true", help="no progress on stderr")
    dg.set_defaults(func=_cmd_diagnose)

    gb = sub.add_parser("gap-benchmark", help="diagnose stand-in cases with hidden effects; confusion matrix and shrink")
    gb.add_argument("--cases", type=int, default=51, help="number of cases, cycling through the vocabulary, the two-effect labels "
                    "and the independent generators (default 51: 3 each)")
    gb.add_argument("--labels", default=None, metavar="A,B,...", help="cycle through these labels only (e.g. unexplained,none)")
    gb.add_argument("--seed", type=int, default=None, help="seed of the first case (default 0: the development seeds)")
    gb.add_argument("--held-out", action="store_true",
                    help="the held-out seeds (gap/benchmark.py HELD_OUT_SEED), never used while the method was developed")
    gb.add_argument("--out", default=None, metavar="DIR", help="keep the cases' bags here (default: a temporary directory)")
    gb.add_argument("--json", default=None, metavar="FILE", help="write the per-case results and the summary")
    gb.add_argument("--duration", type=float, default=30.0, help="seconds per bag (default 30)")
    gb.set_defaults(func=_cmd_gap_benchmark)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # typed project errors carry their own advice
        from .plugins import PluginError
        from .rig.params import RigConfigError
        from .errors import HubbeamError

        if isinstance(e, (RigConfigError, HubbeamError, PluginError, FileNotFoundError, FileExistsError, ValueError)):
            print(f"hubbeam {args.command}: error: {e}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
