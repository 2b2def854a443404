"""
``orient-traj demo``: the main job on the paper's defaults, end to end, with progress.

The node records the paper's Table 1 case once per method and one bag is replayed
(:func:`orient_traj.ros.demo.record`); then every recorded bag is read back, described and
drawn, and every method is compared on the same case.
"""
from pathlib import Path
import shlex
import sys
import time

from orient_traj.cli.common import CommandFailed, OneLineParser, run

PROG = 'orient-traj demo'


def _progress(message):
    print(f'demo: {message}', file=sys.stderr, flush=True)


def build_parser():
    """Return the parser of ``orient-traj demo``."""
    parser = OneLineParser(prog=PROG, description="The main job on the paper's defaults, end "
                           'to end, with progress.')
    parser.add_argument('-o', '--output', default='demo_out', metavar='DIR',
                        help='where to write bags, figures and tables (default demo_out)')
    return parser


def main(argv=None):
    """Run ``orient-traj demo [-o DIR]``; return the exit status."""
    return run(PROG, lambda: _demo(build_parser().parse_args(argv)))


def run_demo(output):
    """
    Run the whole demo into ``output``; return a dict of what it made.

    Returns
    -------
    dict
        ``bags`` (method → bag directory), ``figures`` (method → PNG paths), ``compare``
        (what :func:`orient_traj.compare.compare_case` returned), ``replay`` (its report)
        and ``output``.

    """
    from orient_traj import plot
    from orient_traj.bag.info import info
    from orient_traj.compare import compare_case
    from orient_traj.ros import demo
    from orient_traj.series import load_series

    plot.require_matplotlib()
    output = Path(output)
    made = demo.record(output, _progress)
    (output / 'info').mkdir(exist_ok=True)
    figures = {}
    for method, bag in made['bags'].items():
        text = info(str(bag))
        (output / 'info' / f'{method}.txt').write_text(text + '\n', encoding='utf-8')
        figures[method] = plot.plot_series(load_series(str(bag)),
                                           str(output / 'figures' / method))
        _progress(f'read back {bag.name}: {len(figures[method])} figures')
    _progress('comparing every method on Table 1')
    defaults = made['defaults']
    table = compare_case(defaults['start'], defaults['goal'], output / 'compare',
                         duration=demo.DURATION, rate=demo.RATE)
    return {'bags': made['bags'], 'figures': figures, 'compare': table,
            'replay': made['replay'], 'output': output}


def _demo(args):
    began = time.monotonic()
    try:
        made = run_demo(args.output)
    except RuntimeError as err:
        raise CommandFailed(err) from err
    out = made['output']
    print(f'\norient-traj demo: done in {time.monotonic() - began:.1f} s. Everything is in '
          f'{out}/:')
    print(f'  bags/        {len(made["bags"])} recorded runs (orient-traj info / replay / plot)')
    print('  info/        what `orient-traj info` says of each bag')
    print("  figures/     the paper's figures from each recording (sphere trace, V, ω, α)")
    print('  compare/     every method side by side + metrics.md / metrics.csv')
    print(f"  node.log     the node's log\n\nreplay: {made['replay']}\n")
    print((out / 'compare' / 'metrics.md').read_text(encoding='utf-8')
          if (out / 'compare' / 'metrics.md').exists() else '')
    print('To see it live (design a case, open these bags, drive a node):\n'
          f'  .venv/bin/orient-traj gui --bags {shlex.quote(str(out / "bags"))}')
    return 0
