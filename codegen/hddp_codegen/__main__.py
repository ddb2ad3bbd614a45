"""Command line of the codegen stage: ``scripts/codegen <command> --help``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import pinocchio as pin

from . import CODEGEN_VERSION, fixtures
from .io import write_atomic
from .robots import CATALOG, ROOT, DerivedModel, RobotError, catalog_source, load_reduced, resolve_urdf, sha256_file
from .urdf_writer import write_urdf


def derived_model_text(model: DerivedModel, source: Path, command: str) -> str:
    """The URDF text of a derived model, with the header that says how it was made."""
    reduced = load_reduced(source, model.keep, model.lock)
    kept = ", ".join(list(reduced.names)[1:])
    header = [
        f"{model.name}: made by hddp codegen (format {CODEGEN_VERSION}); do not edit.",
        f"Command: {command}",
        f"Source: {model.source} (sha256 {sha256_file(source)}), read with Pinocchio {pin.__version__}.",
        f"Degrees of freedom ({reduced.nv}): {kept}.",
        "Every other joint is locked"
        + (" at " + ", ".join(f"{k}={v}" for k, v in model.lock.items()) + ", the rest" if model.lock else "")
        + " at its neutral position; fixed and locked joints are lumped into their parent body;",
        "each remaining link is kept as a massless frame on a fixed joint. Fixed base.",
    ]
    if model.note:
        header.append(f"Model: {model.note}.")
    return write_urdf(reduced, model.name, header)


def cmd_derive_model(args: argparse.Namespace) -> int:
    if args.urdf:
        if not args.name or not args.out:
            raise RobotError("--urdf needs --name and --out")
        lock = dict(_parse_lock(s) for s in args.lock)
        model = DerivedModel(name=args.name, source=args.urdf, keep=args.keep or None, lock=lock)
        text = derived_model_text(model, resolve_urdf(args.urdf), "scripts/codegen derive-model " + " ".join(sys.argv[2:]))
        write_atomic(Path(args.out), text)
        print(f"wrote {args.out}")
        return 0
    names = args.names or list(CATALOG)
    for name in names:
        if name not in CATALOG:
            raise RobotError(f"unknown model '{name}'; the catalog has: {', '.join(CATALOG)} (or use --urdf)")
        model = CATALOG[name]
        if not model.source_available():
            print(f"skipped {name}: its reference {model.source} is not here", file=sys.stderr)
            continue
        text = derived_model_text(model, catalog_source(model), f"scripts/codegen derive-model {name}")
        write_atomic(model.output, text)
        print(f"wrote {model.output.relative_to(ROOT)}")
    return 0


def _parse_lock(spec: str) -> tuple[str, float]:
    name, sep, value = spec.partition("=")
    if not sep:
        raise RobotError(f"--lock {spec}: write JOINT=VALUE, e.g. --lock panda_finger_joint1=0.02")
    try:
        return name, float(value)
    except ValueError:
        raise RobotError(f"--lock {spec}: '{value}' is not a number") from None


def cmd_fixtures(args: argparse.Namespace) -> int:
    for robot in fixtures.FIXTURE_ROBOTS:
        write_atomic(robot.output, fixtures.render(fixtures.compute(robot)))
        print(f"wrote {robot.output.relative_to(ROOT)}")
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from .generate import GENERATED, RobotSpec, generate

    out_dir = Path(args.out_dir) if args.out_dir else ROOT / "generated"
    if args.urdf:
        if not (args.name and args.frames and args.dt):
            raise RobotError("--urdf needs --name, --frames and --dt")
        specs = [RobotSpec(args.name, args.urdf, tuple(args.frames), args.dt, tuple(args.keep) or None, dict(_parse_lock(s) for s in args.lock),
                           tuple(args.armature))]
    else:
        names = args.names or list(GENERATED)
        unknown = [n for n in names if n not in GENERATED]
        if unknown:
            raise RobotError(f"unknown robot {unknown[0]}; the catalog has: {', '.join(GENERATED)} (or use --urdf)")
        specs = [GENERATED[n] for n in names]
        if args.armature:
            specs = [dataclasses.replace(spec, armature=tuple(args.armature)) for spec in specs]
    for spec in specs:
        print(f"generating {spec.name} ...", flush=True)
        target = generate(spec, out_dir)
        size = sum(f.stat().st_size for f in target.iterdir())
        print(f"wrote {target} ({size / 1e3:.0f} kB)")
    checks = " && ".join(f"cargo run --release -- check-derivatives --robot {spec.name}" for spec in specs)
    print(f"now rebuild (cargo build --release) and check: {checks}")
    return 0


def _parse_starts(spec: str) -> tuple[float, ...]:
    from .reference import ProblemError

    try:
        starts = tuple(float(s) for s in spec.split(","))
    except ValueError:
        raise ProblemError("--starts", f"'{spec}': give positive numbers separated by commas, e.g. 1e1,1e3,1e5") from None
    if not starts or not all(s > 0 and s < float("inf") for s in starts):
        raise ProblemError("--starts", f"'{spec}': give positive numbers separated by commas, e.g. 1e1,1e3,1e5")
    return starts


def cmd_reference(args: argparse.Namespace) -> int:
    from . import reference

    try:
        starts = reference.RHO_STARTS if args.starts is None else _parse_starts(args.starts)
        failed = reference.run_batch(args.problems, args.out_dir, args.verbose, args.tol_abs, args.max_iter, args.jobs,
                                     rho_starts=starts, start=args.start, hard_limits=args.hard_limits)
    except reference.ProblemError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if failed:
        print(f"error: {failed} of the problems failed (see above)", file=sys.stderr)
        return 1
    return 0


def cmd_reach(args: argparse.Namespace) -> int:
    from .reach import reach_optimum

    best = reach_optimum(args.robot, args.frame, args.target, args.starts, args.seed, args.within_limits)
    joints = "within the URDF's position limits" if args.within_limits else "without joint limits"
    print(f"{args.robot} {args.frame}, target {list(args.target)} m, {joints}, best of {best.starts} starts:")
    print(f"  min |h(q) - t|^2 = {best.cost:.4e} m^2 ({1e3 * best.distance:.3f} mm), frame at {best.position.round(4).tolist()} m")
    print("  q = " + " ".join(f"{v:.4f}" for v in best.q))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scripts/codegen", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("derive-model", help="reduce and lump a URDF into the project's own URDF")
    p.add_argument("names", nargs="*", help=f"catalog models to derive into models/ (default: all of {', '.join(CATALOG)})")
    p.add_argument("--urdf", help="derive from this URDF (or example-robot-data:<path>) instead of the catalog")
    p.add_argument("--name", help="robot name (with --urdf)")
    p.add_argument("--keep", nargs="+", default=[], metavar="JOINT", help="joints to keep; all others are locked at neutral")
    p.add_argument("--lock", nargs="+", default=[], metavar="JOINT=VALUE", help="joints to lock at a value")
    p.add_argument("--out", help="output URDF path (with --urdf)")
    p.set_defaults(run=cmd_derive_model)

    p = sub.add_parser("fixtures", help="write Pinocchio reference values for the Rust tests")
    p.set_defaults(run=cmd_fixtures)

    p = sub.add_parser("generate", help="emit C for a robot's dynamics and task derivatives into generated/<name>/")
    p.add_argument("names", nargs="*", help="catalog robots to generate (default: all)")
    p.add_argument("--urdf", help="generate from this URDF instead of the catalog")
    p.add_argument("--name", help="robot name, a C identifier (with --urdf)")
    p.add_argument("--frames", nargs="+", default=[], metavar="FRAME", help="task frames (links) with reaching costs")
    p.add_argument("--dt", type=float, help="time step of the discrete dynamics, s")
    p.add_argument("--keep", nargs="+", default=[], metavar="JOINT", help="joints to keep; all others are locked at neutral")
    p.add_argument("--lock", nargs="+", default=[], metavar="JOINT=VALUE", help="joints to lock at a value")
    p.add_argument("--armature", nargs="+", type=float, default=[], metavar="VALUE",
                   help="reflected rotor inertia added to the mass matrix (kg m^2), as Pinocchio's model.armature: "
                        "one value for every joint, or one per joint in the model's order (default: none)")
    p.add_argument("--out-dir", help="parent folder of the output (default: generated/)")
    p.set_defaults(run=cmd_generate)

    p = sub.add_parser(
        "reference",
        help="reference solutions of problem files: a lexicographic cascade of NLPs solved by IPOPT",
        description="Solves hddp problem files (TOML, see src/problem/file.rs) as a cascade of NLPs "
        "(stage k: min G_k s.t. dynamics and G_j <= G_j* + tol_abs for j < k) with IPOPT, re-simulates the "
        "optimal controls with Pinocchio, and writes one JSON per problem.",
    )
    p.add_argument("problems", nargs="+", metavar="PROBLEM", help="problem files, or folders of *.toml")
    p.add_argument("--out-dir", help="output folder (default: tests/reference/); each output is <stem>.json")
    p.add_argument("--verbose", action="store_true", help="IPOPT's iteration log and each penalty step")
    p.add_argument("--tol-abs", type=float, help="override settings.tol_abs, the slack of every hierarchy constraint")
    p.add_argument("--max-iter", type=int, default=3000,
                   help="IPOPT iteration cap of a solve (default 3000; the steps of a penalty continuation get at most 1000, then 300)")
    p.add_argument("--jobs", type=int, default=1, help="problems solved in parallel (one process each)")
    p.add_argument("--starts", help="first penalties of the continuations of each constrained stage, relative to its "
                   "objective, comma-separated (default 1e1,1e4,1e6); the lowest optimum wins")
    p.add_argument("--start", metavar="SOLUTION.json",
                   help="start the cascade from the controls of a solution (hddp solve --out, or a reference) instead "
                   "of the problem's initial controls: a local lexicographic optimum near it (one problem only)")
    p.add_argument("--hard-limits", action="store_true",
                   help="the joint_limits tasks' bounds also bound the NLP's states (a stricter problem, well posed "
                   "where the hinge's constraint degenerates: velocity limits)")
    p.set_defaults(run=cmd_reference)

    p = sub.add_parser(
        "reach",
        help="how close a frame can get to a target at all (static optimum over every posture, IPOPT)",
        description="The least |h(q) - t|^2 of a frame of a generated robot over its postures: the floor under a "
        "reaching task's cost, solved by IPOPT from random postures on the generated code's kinematics.",
    )
    p.add_argument("robot", help="a generated robot (generated/<robot>/)")
    p.add_argument("frame", help="the task frame")
    p.add_argument("target", nargs=3, type=float, metavar=("X", "Y", "Z"), help="target, m, world frame")
    p.add_argument("--starts", type=int, default=40, help="random starting postures (default 40)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starting postures (default 0)")
    p.add_argument("--within-limits", action="store_true", help="bound each joint by the URDF's position limits")
    p.set_defaults(run=cmd_reach)

    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except RobotError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
