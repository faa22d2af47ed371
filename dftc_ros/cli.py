"""``dftc``: the command-line tool (prepare, tree, report, bench, demo).

``dftc report NAME`` and ``dftc bench NAME`` run the module ``dftc_ros.reports.NAME`` or
``dftc_ros.bench.NAME`` (dashes in NAME become underscores). Each such module defines
``DESCRIPTION`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``; a new module is
picked up without touching this file.
"""

import argparse
import importlib
import pkgutil
import sys
from typing import List, Optional

from dftc_ros.core.errors import DftcError
from dftc_ros.interrupts import Interrupts


def _plugin_modules(package: str):
    """Yield (command name, module name) for every plugin module of ``package``."""
    pkg = importlib.import_module(package)
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        if info.name.startswith('_') or info.ispkg:
            continue
        yield info.name.replace('_', '-'), f'{package}.{info.name}'


def _add_plugin_group(subparsers, group: str, package: str, help_text: str):
    parser = subparsers.add_parser(group, help=help_text, description=help_text)
    inner = parser.add_subparsers(dest='plugin', metavar='NAME', required=True)
    for command, module_name in _plugin_modules(package):
        module = importlib.import_module(module_name)
        if not all(hasattr(module, a) for a in ('DESCRIPTION', 'add_arguments', 'run')):
            continue
        sub = inner.add_parser(command, help=module.DESCRIPTION,
                               description=module.DESCRIPTION)
        module.add_arguments(sub)
        sub.set_defaults(handler=module.run)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='dftc',
        description='dftc_ros: time-critical collision detection for deformable objects.')
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)

    from dftc_ros import prepare_cli
    prep = subparsers.add_parser('prepare', help=prepare_cli.DESCRIPTION,
                                 description=prepare_cli.DESCRIPTION)
    prepare_cli.add_arguments(prep)
    prep.set_defaults(handler=prepare_cli.run)

    from dftc_ros import tree_cli
    tree = subparsers.add_parser('tree', help=tree_cli.DESCRIPTION,
                                 description=tree_cli.DESCRIPTION)
    tree_cli.add_arguments(tree)
    tree.set_defaults(handler=tree_cli.run)

    from dftc_ros import demo
    demo_parser = subparsers.add_parser('demo', help=demo.DESCRIPTION,
                                        description=demo.DESCRIPTION)
    demo.add_arguments(demo_parser)
    demo_parser.set_defaults(handler=demo.run)

    _add_plugin_group(subparsers, 'report', 'dftc_ros.reports',
                      'Write a study (CSV, markdown, plots) into an output folder.')
    _add_plugin_group(subparsers, 'bench', 'dftc_ros.bench',
                      'Run a benchmark and print medians and ratios against peers.')
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Run one ``dftc`` command; Ctrl-C (or SIGTERM) ends it quietly with status 130 (143)."""
    command = 'dftc'
    with Interrupts() as interrupts:
        try:
            parser = build_parser()
            args = parser.parse_args(argv)
            command = f'dftc {args.command}'
            return int(args.handler(args) or 0)
        except KeyboardInterrupt:
            pass
        except DftcError as error:
            if interrupts.status is None:
                print(f'{command}: error: {error}', file=sys.stderr)
                return 2
        except Exception:
            # after a signal, an error is its consequence: a KeyboardInterrupt raised while
            # numba ran compiled code surfaces as "SystemError: ... returned a result with
            # an exception set" (seen in test_interrupts, 1 run in 2)
            if interrupts.status is None:
                raise
    print(f'{command}: interrupted', file=sys.stderr)
    return interrupts.status or 130


if __name__ == '__main__':
    sys.exit(main())
