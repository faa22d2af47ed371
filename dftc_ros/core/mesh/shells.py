"""Overlapping closed shells of one mesh file: the body they form is their union.

CAD exports, game models and kit-bashed meshes often build one body from closed parts that
overlap (a handle pushed into a mug, two boxes, a head with eyeballs inside it). Each part is
a closed shell and the body is their union; taken as they are, the shells' inner parts would
be surface inside the body. :func:`unite_shells` computes that union's surface with
manifold3d (through trimesh's boolean union; manifold3d is the exact, robust mesh-boolean
library trimesh, OpenSCAD and Blender use), and says what it did:

- a shell lying wholly inside another is dropped by the union (its volume is inside anyway);
- a shell wound inward that lies inside another is a *cavity* (a hollow body): refused,
  since the union would fill it and the body would weigh more than it should;
- shells that touch nothing stay separate bodies after the union: the caller decides
  whether that is allowed (``dftc tree``) or refused (a scene object is one body).
"""

from typing import List, Sequence, Tuple

from dftc_ros.core.errors import MeshError
from dftc_ros.core.mesh import mesh_io
from dftc_ros.core.mesh.winding import inside_mask
import numpy as np

#: What to do when the union cannot be computed here.
UNION_FIX = ('the defect is in this file: union the shells into one closed surface in a '
             'mesh editor (a boolean union), or give each shell its own object')


def given_inward(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Tell whether a closed shell is consistently wound inward as given (a cavity's shell)."""
    return (mesh_io.winding_is_consistent(faces)
            and mesh_io.signed_volume(vertices, faces) < 0.0)


def nesting(parts: Sequence[mesh_io.DenseMesh]) -> List[int]:
    """Return, for each shell, the index of a shell that wholly contains it, or -1."""
    inside = []
    for i, part in enumerate(parts):
        holder = -1
        for j, other in enumerate(parts):
            if i != j and inside_mask(other.vertices, other.faces, part.vertices).all():
                holder = j
                break
        inside.append(holder)
    return inside


def boolean_union(parts: Sequence[mesh_io.DenseMesh],
                  source: str) -> Tuple[np.ndarray, np.ndarray]:
    """Return the (vertices, faces) of the union of closed outward shells (manifold3d)."""
    try:
        import manifold3d  # noqa: F401 -- trimesh's 'manifold' engine
        import trimesh
    except ImportError:
        raise MeshError(source, f'{len(parts)} shells that overlap, and the mesh-boolean '
                        'library manifold3d is not installed to unite them',
                        'pip install manifold3d (in dftc_ros[repair]); or ' + UNION_FIX
                        ) from None
    meshes = [trimesh.Trimesh(p.vertices, p.faces, process=False) for p in parts]
    try:
        united = trimesh.boolean.union(meshes, engine='manifold')
    except Exception as error:  # noqa: B902 -- the library's own reason is passed on
        raise MeshError(source, f'the union of its {len(parts)} overlapping shells failed '
                        f'({error})', UNION_FIX) from None
    return (np.asarray(united.vertices, dtype=np.float64),
            np.asarray(united.faces, dtype=np.int64))


def unite_shells(parts: Sequence[mesh_io.DenseMesh], inward: Sequence[bool],
                 source: str) -> Tuple[np.ndarray, np.ndarray, List[str]]:
    """Unite overlapping closed shells; return (vertices, faces, notes for the repairs).

    parts: each shell validated on its own (closed, consistent, outward). inward: whether
    each was wound inward in the file (see :func:`given_inward`). Raises MeshError for a
    cavity or when the union fails.
    """
    holders = nesting(parts)
    notes = []
    for k, holder in enumerate(holders):
        if holder < 0:
            continue
        if inward[k]:
            raise MeshError(source, f'shell {k + 1} of {len(parts)} is wound inward inside '
                            f'shell {holder + 1}: a hollow body (a cavity)',
                            'a soft object is solid here; fill the cavity (delete the inner '
                            'shell) in a mesh editor, or give it its own object')
        notes.append(f'shell {k + 1} of {len(parts)} lies inside shell {holder + 1}: '
                     'dropped by the union')
    vertices, faces = boolean_union(parts, source)
    before = sum(p.faces.shape[0] for p in parts)
    notes.insert(0, f'united {len(parts)} overlapping closed shells into their union with '
                 f'manifold3d ({before} -> {faces.shape[0]} triangles)')
    return vertices, faces, notes
