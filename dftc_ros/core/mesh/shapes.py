"""Procedural closed surfaces, so defaults and tests need no mesh files.

Every generator returns ``(vertices, faces)``: vertices (N, 3) float64 in metres, centred on
the origin; faces (F, 3) int64, counter-clockwise seen from outside (outward normals), one
watertight body. :func:`make_shape` builds any of them from a scene's ``shape`` mapping.
"""

import math
from typing import Callable, Dict, Optional, Tuple

from dftc_ros.core.errors import MeshError
import numpy as np
import trimesh

Surface = Tuple[np.ndarray, np.ndarray]


def _as_surface(mesh: trimesh.Trimesh) -> Surface:
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    return vertices, faces


def sphere(radius: float = 0.1, subdivisions: int = 3) -> Surface:
    """Icosphere: radius in metres; 20 * 4**subdivisions faces."""
    return _as_surface(trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius))


def capsule(radius: float = 0.05, length: float = 0.2, sections: int = 24) -> Surface:
    """Capsule along z: ``length`` is the cylinder part between the two hemisphere centres."""
    mesh = trimesh.creation.capsule(height=length, radius=radius, count=[sections, sections])
    mesh.vertices -= mesh.vertices.mean(axis=0)
    return _as_surface(mesh)


def box(extents=(0.2, 0.1, 0.1), resolution: float = 0.02) -> Surface:
    """Axis-aligned box with every side split into squares of about ``resolution`` metres.

    A box of 12 triangles is a poor dense surface (long thin triangles, no interior points for
    the sphere tree), so each side is a regular grid of two triangles per cell.
    """
    extents = np.asarray(extents, dtype=np.float64)
    counts = np.maximum(1, np.ceil(extents / resolution).astype(int))
    half = extents / 2.0
    vertex_index: Dict[Tuple[int, int, int], int] = {}
    vertices = []
    faces = []

    def index_of(ijk):
        key = tuple(int(v) for v in ijk)
        found = vertex_index.get(key)
        if found is None:
            found = len(vertices)
            vertex_index[key] = found
            vertices.append(-half + extents * np.asarray(key) / counts)
        return found

    for axis in range(3):
        u_axis, v_axis = (axis + 1) % 3, (axis + 2) % 3
        for side in (0, counts[axis]):
            for i in range(counts[u_axis]):
                for j in range(counts[v_axis]):
                    corners = []
                    for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        ijk = [0, 0, 0]
                        ijk[axis] = side
                        ijk[u_axis] = i + du
                        ijk[v_axis] = j + dv
                        corners.append(index_of(ijk))
                    a, b, c, d = corners
                    # (u, v, axis) is right-handed, so (a, b, c) is counter-clockwise seen from
                    # +axis: keep it on the far side, flip it on the near side.
                    if side == 0:
                        faces.extend(((a, c, b), (a, d, c)))
                    else:
                        faces.extend(((a, b, c), (a, c, d)))
    return np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)


def torus(major_radius: float = 0.1, minor_radius: float = 0.035, major_sections: int = 48,
          minor_sections: int = 24) -> Surface:
    """Torus around z: ring radius ``major_radius``, tube radius ``minor_radius``, metres."""
    if minor_radius >= major_radius:
        raise MeshError('shape torus', f'minor_radius {minor_radius} must be below '
                        f'major_radius {major_radius} (the tube would self-intersect)')
    mesh = trimesh.creation.torus(major_radius, minor_radius, major_sections=major_sections,
                                  minor_sections=minor_sections)
    return _as_surface(mesh)


def blob(radius: float = 0.1, noise: float = 0.2, seed: int = 0, subdivisions: int = 4,
         lobes: int = 6) -> Surface:
    """Build a smooth, noisy, star-shaped body: an icosphere pushed out by smooth noise.

    r(u) = radius * (1 + noise * s(u)), where s is a seeded sum of ``lobes`` low-frequency
    waves over the unit direction u scaled into [-1, 1]; ``noise`` < 0.6 keeps the surface
    star-shaped and free of self-intersection.
    """
    if not 0.0 <= noise < 0.6:
        raise MeshError('shape blob', f'noise {noise} outside [0, 0.6)',
                        'larger values can fold the surface over itself')
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    directions = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    wave_dirs = rng.normal(size=(lobes, 3))
    wave_dirs /= np.linalg.norm(wave_dirs, axis=1, keepdims=True)
    frequencies = rng.uniform(1.0, 2.5, size=lobes)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=lobes)
    weights = rng.uniform(0.5, 1.0, size=lobes)
    field = np.sin(directions @ (wave_dirs * frequencies[:, None]).T + phases) @ weights
    field /= max(np.abs(field).max(), 1e-12)
    vertices = directions * (radius * (1.0 + noise * field))[:, None]
    vertices -= vertices.mean(axis=0)
    return np.ascontiguousarray(vertices), np.ascontiguousarray(mesh.faces, dtype=np.int64)


SHAPES: Dict[str, Callable[..., Surface]] = {
    'sphere': sphere,
    'capsule': capsule,
    'box': box,
    'torus': torus,
    'blob': blob,
}


#: Allowed parameters of each procedural shape: name -> (low, high, integer, length), where
#: length is None for a number or the size of a list of numbers (each in the range).
SHAPE_PARAMETERS: Dict[str, Dict[str, Tuple[float, float, bool, Optional[int]]]] = {
    'sphere': {'radius': (1e-4, 1e3, False, None), 'subdivisions': (0, 8, True, None)},
    'capsule': {'radius': (1e-4, 1e3, False, None), 'length': (0.0, 1e3, False, None),
                'sections': (3, 512, True, None)},
    'box': {'extents': (1e-4, 1e3, False, 3), 'resolution': (1e-4, 1e3, False, None)},
    'torus': {'major_radius': (1e-4, 1e3, False, None), 'minor_radius': (1e-4, 1e3, False, None),
              'major_sections': (3, 2048, True, None), 'minor_sections': (3, 2048, True, None)},
    'blob': {'radius': (1e-4, 1e3, False, None), 'noise': (0.0, 0.599, False, None),
             'seed': (0, 2 ** 31 - 1, True, None), 'subdivisions': (0, 8, True, None),
             'lobes': (1, 64, True, None)},
}


def shape_defaults(kind: str) -> Dict[str, object]:
    """Return the default parameters of procedural shape ``kind`` (its generator's)."""
    import inspect

    signature = inspect.signature(SHAPES[kind])
    return {name: p.default for name, p in signature.parameters.items()}


def surface_size(kind: str, params) -> Tuple[int, int]:
    """Return (vertices, faces) the generator of ``kind`` makes with ``params`` (validated).

    Exact for sphere, blob, box and torus; for the capsule within a few vertices. Cheap:
    nothing is built, so a scene can be judged before any work starts.
    """
    p = {**shape_defaults(kind), **params}
    if kind in ('sphere', 'blob'):
        faces = 20 * 4 ** int(p['subdivisions'])
        return faces // 2 + 2, faces
    if kind == 'capsule':
        n = int(p['sections'])
        return n * n + 2, 2 * n * n
    if kind == 'box':
        counts = [max(1, math.ceil(e / p['resolution'])) for e in p['extents']]
        cells = counts[0] * counts[1] + counts[1] * counts[2] + counts[2] * counts[0]
        return 2 * cells + 2, 4 * cells
    n = int(p['major_sections']) * int(p['minor_sections'])
    return n, 2 * n


def make_shape(kind: str, **params) -> Surface:
    """Build the procedural shape ``kind`` with keyword ``params`` (see each generator)."""
    try:
        generator = SHAPES[kind]
    except KeyError:
        raise MeshError(f'shape {kind!r}', 'unknown procedural shape',
                        'expected one of ' + ', '.join(sorted(SHAPES))) from None
    try:
        return generator(**params)
    except TypeError as error:
        raise MeshError(f'shape {kind}', f'bad parameters {params}: {error}') from None
