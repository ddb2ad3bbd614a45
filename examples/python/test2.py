"""The paper's Test 2 from Python: solve it with strict priorities, print the costs, and plot
each task's cost over the iterations (matplotlib, optional).

    pip install .            # from the checkout (builds the bindings with maturin)
    python examples/python/test2.py [--plot errors.png]
"""

import argparse
from pathlib import Path

import hddp

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plot", type=Path, help="write the per-iteration costs as an image (needs matplotlib)")
    parser.add_argument("--max-iterations", type=int, default=100)
    args = parser.parse_args()

    problem = hddp.load_problem(ROOT / "examples" / "test2.toml", max_iterations=args.max_iterations)
    solution = problem.solve()
    print(f"{problem}: {solution.status} after {solution.iterations} iterations in {solution.solve_time:.2f} s")
    for name, cost in zip(solution.task_names, solution.costs):
        print(f"  {name:<16} {cost:.4e}")

    if args.plot:
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError:
            raise SystemExit("error: --plot needs matplotlib (pip install matplotlib)") from None
        fig, ax = plt.subplots(figsize=(6, 4))
        for k, name in enumerate(solution.task_names):
            ax.semilogy(range(1, solution.iterations + 1), solution.log_costs[:, k], label=name)
        ax.set_xlabel("iteration")
        ax.set_ylabel("cost")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
