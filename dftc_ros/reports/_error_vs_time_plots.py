"""Plots of ``dftc report error-vs-time`` (:mod:`dftc_ros.reports.error_vs_time`).

``error_vs_time.png`` (errors against the actual query time), ``overshoot.png`` (query time and
overshoot against the deadline) and ``error_vs_tests.png`` (errors against a budget in sphere
tests), BFS and DFS as two curves each; the figures are described in ``doc/reports.md``.
"""

from pathlib import Path
from typing import Sequence

import numpy as np


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


STYLE = {'breadth_first': {'color': 'tab:blue', 'marker': 'o', 'linestyle': '-', 'label': 'BFS'},
         'depth_first': {'color': 'tab:red', 'marker': 's', 'linestyle': '--', 'label': 'DFS'}}


def _series(rows, scene, order, x, y):
    chosen = [r for r in rows if r['scene'] == scene and r['order'] == order]
    return np.array([r[x] for r in chosen]), np.array([r[y] for r in chosen])


def plot_error_vs_time(path: Path, binned_rows, scenes: Sequence[str]) -> None:
    """Plot per scene: force, coarse / dense contact and depth errors vs the actual query time.

    binned_rows: :func:`dftc_ros.reports.error_vs_time.binned` rows (every measured query,
    binned by its own elapsed time).
    One row of panels per scene, BFS and DFS as two curves; the force error on a
    symmetric-log axis.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(len(scenes), 4, figsize=(17, 3.3 * len(scenes)), squeeze=False)
    titles = ('forces vs exhaustive answer', 'coarse contact vertices vs dense truth',
              'dense contact vertices vs dense truth', 'deepest overlap vs dense penetration')
    for i, scene in enumerate(scenes):
        ax_force, ax_coarse, ax_dense, ax_depth = axes[i]
        for order, style in STYLE.items():
            x, force = _series(binned_rows, scene, order, 'elapsed_median_s', 'force_error_rel')
            x = x * 1e6
            ax_force.plot(x, force, **style)
            for ax, prefix in ((ax_coarse, 'contact'), (ax_dense, 'dense')):
                _, recall = _series(binned_rows, scene, order, 'elapsed_median_s',
                                    f'{prefix}_recall')
                _, precision = _series(binned_rows, scene, order, 'elapsed_median_s',
                                       f'{prefix}_precision')
                ax.plot(x, recall, **dict(style, label=f'{style["label"]} recall'))
                ax.plot(x, precision, **dict(style, linestyle=':', marker='x',
                                             label=f'{style["label"]} precision'))
                ax.set_ylim(-0.03, 1.03)
            _, depth = _series(binned_rows, scene, order, 'elapsed_median_s',
                               'max_penetration_error')
            ax_depth.plot(x, depth * 1e3, **style)
        ax_force.set_yscale('symlog', linthresh=0.01)
        ax_force.set_ylim(bottom=0.0)
        ax_force.set_ylabel(f'{scene}\nforce error (rel. L2)')
        ax_coarse.set_ylabel('recall / precision')
        ax_dense.set_ylabel('recall / precision')
        ax_depth.set_ylabel('|max depth error| (mm)')
        for ax in axes[i]:
            if ax.has_data():  # a log axis of no data cannot scale
                ax.set_xscale('log')
            ax.grid(True, which='both', alpha=0.3)
        if i == 0:
            for ax, title in zip(axes[i], titles):
                ax.set_title(title, fontsize=10)
            ax_force.legend(fontsize=8)
            ax_coarse.legend(fontsize=7)
        if i == len(scenes) - 1:
            for ax in axes[i]:
                ax.set_xlabel('actual query time (us, bin median)')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_overshoot(path: Path, rows, scenes: Sequence[str]) -> None:
    """Per scene: elapsed p50 / p99 against the deadline (with y = x), and overshoot p99."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(scenes), 2, figsize=(10, 3.2 * len(scenes)), squeeze=False)
    for i, scene in enumerate(scenes):
        ax_time, ax_over = axes[i]
        for order, style in STYLE.items():
            deadline, p50 = _series(rows, scene, order, 'deadline_s', 'elapsed_p50_s')
            _, p99 = _series(rows, scene, order, 'deadline_s', 'elapsed_p99_s')
            _, over = _series(rows, scene, order, 'deadline_s', 'overshoot_p99_s')
            ax_time.plot(deadline, p50, **dict(style, label=f'{style["label"]} p50'))
            ax_time.plot(deadline, p99, **dict(style, linestyle=':', marker='x',
                                               label=f'{style["label"]} p99'))
            ax_over.plot(deadline, over, **style)
        low = min(r['deadline_s'] for r in rows if r['scene'] == scene)
        ax_time.plot([low, 1.0], [low, 1.0], color='0.5', linewidth=0.8, label='deadline')
        ax_time.set_xscale('log')
        ax_time.set_yscale('log')
        ax_time.set_ylabel(f'{scene}\nwhole query time (s)')
        ax_over.set_xscale('log')
        ax_over.set_yscale('symlog', linthresh=1e-6)
        ax_over.set_ylim(bottom=0.0)
        ax_over.set_ylabel('overshoot p99 (s)')
        for ax in axes[i]:
            ax.grid(True, which='both', alpha=0.3)
        if i == 0:
            ax_time.legend(fontsize=7)
            ax_over.legend(fontsize=8)
        if i == len(scenes) - 1:
            ax_time.set_xlabel('deadline (s)')
            ax_over.set_xlabel('deadline (s)')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_error_vs_tests(path: Path, rows, scenes: Sequence[str]) -> None:
    """Plot per scene: force error and contact recall / precision vs the sphere-test budget."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(scenes), 2, figsize=(11, 3.0 * len(scenes)), squeeze=False)
    for i, scene in enumerate(scenes):
        ax_force, ax_contact = axes[i]
        for order, style in STYLE.items():
            budget, force = _series(rows, scene, order, 'test_budget', 'force_error_rel')
            budget = np.maximum(budget, 1)
            ax_force.plot(budget, force, **style)
            for column, line, marker, what in (
                    ('dense_recall', '-', style['marker'], 'dense recall'),
                    ('dense_precision', ':', 'x', 'dense precision'),
                    ('contact_recall', '-.', '+', 'coarse recall')):
                _, values = _series(rows, scene, order, 'test_budget', column)
                ax_contact.plot(budget, values, **dict(style, linestyle=line, marker=marker,
                                                       label=f'{style["label"]} {what}'))
        ax_force.set_ylabel(f'{scene}\nforce error (rel. L2)')
        ax_contact.set_ylabel('contact vertices')
        ax_contact.set_ylim(-0.03, 1.03)
        for ax in axes[i]:
            ax.set_xscale('log')
            ax.grid(True, which='both', alpha=0.3)
        if i == 0:
            ax_force.legend(fontsize=8)
            ax_contact.legend(fontsize=7)
        if i == len(scenes) - 1:
            ax_force.set_xlabel('sphere-test budget')
            ax_contact.set_xlabel('sphere-test budget')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
