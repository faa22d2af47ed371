"""Quality figures of a coarse model: size, worst element, predicted stable explicit step.

The stable step of an explicit integrator is set by the stiffest, lightest element: a sliver
shrinks it by orders of magnitude. :func:`step_against_regular` compares a model's predicted
step with that of a regular cube lattice (five-tet split) of the same volume and about the
same vertex count, under the same material; both predictions are the ones DeformableBody makes
(exact rest spectrum), so the ratio is deterministic.
"""

from typing import NamedTuple

from dftc_ros.core.coarse.coarse import coarse_quality, CoarseModel, tet_signed_volumes
from dftc_ros.core.coarse.tet_grid import box_tet_mesh
from dftc_ros.core.physics.material import Material
import numpy as np

#: Material of the step comparison (the shipped scenes' soft solids).
REFERENCE_MATERIAL = Material(youngs_modulus=5.0e4, poisson_ratio=0.3, density=1000.0,
                              damping_psi=2.0, source='coarse quality reference')


class StepComparison(NamedTuple):
    """Predicted stable explicit steps, seconds, and their ratio (model / regular)."""

    model_step: float
    regular_step: float
    regular_vertices: int
    ratio: float


def predicted_step(vertices: np.ndarray, tets: np.ndarray, material: Material,
                   integrator: str = 'rk4') -> float:
    """Return the predicted stable step (s) at rest of a free body, as DeformableBody predicts."""
    from dftc_ros.core.physics.deformable import DeformableBody

    body = DeformableBody(vertices, tets, material, integrator=integrator,
                          gravity=(0.0, 0.0, 0.0), name='coarse quality')
    return float(body.stable_time_step())


def regular_reference(vertex_count: int, volume: float):
    """Return (vertices, tets) of a cube of ``volume`` m^3 split in n^3 cells, (n+1)^3 ~ count."""
    n = max(1, int(round(vertex_count ** (1.0 / 3.0))) - 1)
    edge = volume ** (1.0 / 3.0)
    return box_tet_mesh((edge, edge, edge), (n, n, n))


def step_against_regular(model: CoarseModel, material: Material = REFERENCE_MATERIAL,
                         integrator: str = 'rk4') -> StepComparison:
    """Compare the model's predicted stable step with a regular lattice's (see module doc)."""
    volume = float(tet_signed_volumes(model.vertices, model.tets).sum())
    reference, reference_tets = regular_reference(model.vertices.shape[0], volume)
    step = predicted_step(model.vertices, model.tets, material, integrator)
    regular = predicted_step(reference, reference_tets, material, integrator)
    return StepComparison(step, regular, int(reference.shape[0]), step / regular)


def quality_row(model: CoarseModel, material: Material = REFERENCE_MATERIAL) -> dict:
    """Return coarse_quality(model) plus the step comparison (report columns)."""
    row = coarse_quality(model)
    comparison = step_against_regular(model, material)
    row.update(stable_step=comparison.model_step, regular_step=comparison.regular_step,
               step_ratio=comparison.ratio)
    return row
