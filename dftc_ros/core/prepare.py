"""Offline preparation of scene objects (dense mesh, coarse model, sphere tree), cached on disk.

Each stage is cached separately under ``<cache root>/prepared/`` (see
:func:`dftc_ros.core.cache_dir.default_cache_dir`), keyed by a SHA-256 of everything it depends on:
the dense stage by the mesh file's bytes (or the shape parameters) and scale, the coarse stage by
the dense mesh's arrays and :class:`~dftc_ros.core.coarse.coarse.CoarseParams`, the tree stage by
the dense and coarse arrays and the tree parameters. A stage version constant is part of each key,
so changing an algorithm invalidates exactly its own entries. Entries are ``.npz`` files written
atomically (temporary file, then rename), so concurrent preparers never see half a file.
"""

from dataclasses import dataclass, field, replace
import hashlib
import json
import os
from pathlib import Path
import tempfile
import time
from typing import Callable, Dict, Optional, Tuple

from dftc_ros.core.cache_dir import default_cache_dir
from dftc_ros.core.coarse.coarse import build_coarse_model, CoarseModel
from dftc_ros.core.errors import DftcError, MeshError, PreparationError
from dftc_ros.core.mesh.mesh_io import DenseMesh, mesh_from_spec
from dftc_ros.core.scene import ObjectSpec
import numpy as np

DENSE_STAGE_VERSION = 1
COARSE_STAGE_VERSION = 2  # 2: lattice models by default, density_scale stored


def _digest(*parts) -> str:
    h = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            h.update(str(part.dtype).encode())
            h.update(str(part.shape).encode())
            h.update(np.ascontiguousarray(part).tobytes())
        elif isinstance(part, bytes):
            h.update(part)
        else:
            h.update(json.dumps(part, sort_keys=True, default=str).encode())
        h.update(b'\x00')
    return h.hexdigest()


class PreparedCache:
    """A folder of ``<stage>-<key>.npz`` entries; ``root=None`` uses the default location."""

    def __init__(self, root: Optional[os.PathLike] = None, enabled: bool = True):
        self.root = Path(root) if root is not None else default_cache_dir() / 'prepared'
        self.enabled = enabled

    def _path(self, stage: str, key: str) -> Path:
        return self.root / f'{stage}-{key[:32]}.npz'

    def load(self, stage: str, key: str) -> Optional[Dict[str, np.ndarray]]:
        if not self.enabled:
            return None
        path = self._path(stage, key)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
        except (OSError, ValueError, EOFError):
            return None  # unreadable entry: rebuild and overwrite it
        if str(arrays.get('__key__', '')) != key:
            return None
        return arrays

    def store(self, stage: str, key: str, arrays: Dict[str, np.ndarray]) -> None:
        if not self.enabled:
            return
        self.root.mkdir(parents=True, exist_ok=True)
        path = self._path(stage, key)
        fd, tmp = tempfile.mkstemp(prefix=path.stem, suffix='.tmp.npz', dir=self.root)
        os.close(fd)
        try:
            np.savez(tmp, __key__=np.array(key), **arrays)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)


@dataclass
class StageResult:
    """How one stage went: seconds spent and whether it came from the cache."""

    seconds: float
    cache_hit: bool


@dataclass
class PreparedObject:
    """Everything offline about one object. ``tree`` is None when no pair needs it.

    kernels_s: seconds this object's preparation spent compiling (or loading from numba's
    cache) the kernels of the stages it had to build -- once per process, so only the
    first object that builds a coarse model or a tree pays; not inside ``stages``.
    attention: what the user should know (a fallback of the sphere tree, a unit hint); also
    in ``coarse.notes``, which hold the builder's routine notes too.
    """

    spec: ObjectSpec
    dense: DenseMesh
    coarse: CoarseModel
    tree: Optional[object] = None
    stages: Dict[str, StageResult] = field(default_factory=dict)
    kernels_s: float = 0.0
    attention: Tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.spec.name


_WARM = set()


def warm_up_kernels(stage: str, method: str = 'medial') -> float:
    """Compile or load the numba kernels of a stage ('coarse' or 'tree'); return seconds.

    Runs the stage on a small procedural sphere with the array types of a real build, so
    the real build compiles nothing. Once per process and stage (later calls return 0).
    """
    if (stage, method) in _WARM:
        return 0.0
    start = time.perf_counter()
    if stage == 'coarse':
        from dftc_ros.core.coarse.coarse import CoarseParams
        from dftc_ros.core.mesh.mesh_io import load_shape

        build_coarse_model(load_shape('sphere'), CoarseParams(target_faces=60))
    else:
        from dftc_ros.core.spheretree.standalone import warm_up

        warm_up(method)
    _WARM.add((stage, method))
    return time.perf_counter() - start


def _cached(cache: PreparedCache, stage: str, key: str, build: Callable[[], Dict],
            stages: Dict[str, StageResult], warm: Optional[Callable[[], float]] = None
            ) -> Dict[str, np.ndarray]:
    """Load a stage or build it; ``warm()`` (kernel compile) runs outside the timing."""
    start = time.perf_counter()
    arrays = cache.load(stage, key)
    hit = arrays is not None
    if not hit:
        if warm is not None:
            paused = time.perf_counter()
            stages.setdefault('_kernels', StageResult(0.0, False))
            stages['_kernels'].seconds += warm()
            start += time.perf_counter() - paused
        arrays = build()
        cache.store(stage, key, arrays)
    stages[stage] = StageResult(time.perf_counter() - start, hit)
    return arrays


def _dense_key(spec: ObjectSpec) -> str:
    if spec.mesh is not None:
        try:
            content = Path(spec.mesh).read_bytes()
        except OSError:
            content = b''  # the loader reports the missing file with its own message
        return _digest('dense', DENSE_STAGE_VERSION, Path(spec.mesh).suffix.lower(), content,
                       spec.scale, spec.size)
    return _digest('dense', DENSE_STAGE_VERSION, spec.shape, spec.scale, spec.size)


def _text_array(items: Tuple[str, ...]) -> np.ndarray:
    return np.array(list(items), dtype=np.str_) if items else np.zeros(0, dtype='<U1')


def prepare_dense(spec: ObjectSpec, cache: PreparedCache,
                  stages: Dict[str, StageResult]) -> DenseMesh:
    """Load and validate the object's dense surface (cached)."""
    def build():
        mesh = mesh_from_spec(spec.mesh, spec.shape, spec.scale, spec.size)
        return {'vertices': mesh.vertices, 'faces': mesh.faces,
                'source': np.array(mesh.source), 'repairs': _text_array(mesh.repairs)}

    arrays = _cached(cache, 'dense', _dense_key(spec), build, stages)
    return DenseMesh(arrays['vertices'], arrays['faces'], str(arrays['source']),
                     tuple(str(r) for r in arrays['repairs']))


def prepare_coarse(dense: DenseMesh, spec: ObjectSpec, cache: PreparedCache,
                   stages: Dict[str, StageResult]) -> CoarseModel:
    """Build the coarse model (lattice or TetGen, see coarse.build_coarse_model; cached)."""
    key = _digest('coarse', COARSE_STAGE_VERSION, dense.vertices, dense.faces,
                  spec.coarse.cache_key())

    def build():
        model = build_coarse_model(dense, spec.coarse)
        return {'vertices': model.vertices, 'tets': model.tets,
                'surface_vertices': model.surface_vertices,
                'surface_faces': model.surface_faces,
                'quality': np.array([model.min_radius_ratio, model.min_dihedral_deg,
                                     model.density_scale]),
                'notes': _text_array(model.notes)}

    a = _cached(cache, 'coarse', key, build, stages, lambda: warm_up_kernels('coarse'))
    return CoarseModel(a['vertices'], a['tets'], a['surface_vertices'], a['surface_faces'],
                       float(a['quality'][0]), float(a['quality'][1]),
                       tuple(str(n) for n in a['notes']), float(a['quality'][2]))


def prepare_tree(dense: DenseMesh, coarse: CoarseModel, spec: ObjectSpec,
                 cache: PreparedCache, stages: Dict[str, StageResult], progress=None,
                 notes: Optional[list] = None):
    """Build the object's sphere tree (cached); progress(fraction, text) while building.

    A medial tree whose deepest level holds fewer spheres than one sphere's children (the
    medial axis of a round mesh is nearly a point, so one leaf covers it all and would take
    every contact force on a few vertices) is replaced by the octree of the same parameters;
    what happened is appended to ``notes``.
    """
    from dftc_ros.core.spheretree import build as tree_build
    from dftc_ros.core.spheretree.layout import SphereTree

    options = dict(spec.sphere_tree)
    method = options.pop('method', 'medial')
    options.pop('build', None)   # when to build, not how
    params = tree_build.TreeParams(**options)
    key = _digest('tree', tree_build.BUILDER_VERSION, method, dense.vertices, dense.faces,
                  coarse.vertices, params.cache_key())

    def too_few_leaves(level) -> bool:
        """Return whether a medial tree's deepest level is smaller than ``branching``."""
        return method == 'medial' and params.depth >= 2 and int(
            (level == level.max()).sum()) < params.branching

    def build():
        tree, _ = tree_build.build_sphere_tree_with_info(dense.vertices, dense.faces,
                                                         coarse.vertices, params, method,
                                                         progress=progress)
        leaves = int((tree.level == tree.level.max()).sum())
        if not too_few_leaves(tree.level):
            return dict(tree._asdict())
        tree, _ = tree_build.build_sphere_tree_with_info(dense.vertices, dense.faces,
                                                         coarse.vertices, params, 'octree',
                                                         progress=progress)
        note = (f'sphere tree: the medial method left {leaves} sphere(s) on the deepest '
                f'level (fewer than branching {params.branching}: a nearly round mesh); '
                f'built the octree tree instead ({tree.sphere_count} spheres)')
        return {**tree._asdict(), 'notes': _text_array([note])}

    a = _cached(cache, 'tree', key, build, stages, lambda: warm_up_kernels('tree', method))
    if 'notes' not in a and too_few_leaves(a['level']):  # cached before the fallback
        a = build()
        cache.store('tree', key, a)
    if notes is not None and 'notes' in a:
        notes.extend(str(n) for n in a['notes'])
    return SphereTree(**{name: a[name] for name in SphereTree._fields})


class ObjectPreparationError(PreparationError):
    """A stage of one scene object failed: names the scene, object, field, whose mesh, fix."""


_STAGE_NAMES = {'dense': 'dense mesh', 'coarse': 'coarse model', 'tree': 'sphere tree'}


def _whose(spec: ObjectSpec, stage: str) -> Tuple[str, str, str]:
    """Return (field, whose mesh has the defect, the fix) for a failed stage."""
    if stage == 'dense':
        if spec.mesh is not None and not Path(spec.mesh).is_file():
            return ('mesh', f'the mesh path {spec.mesh}',
                    'correct the path (a relative path is resolved against the folder of '
                    'the scene file, ${NAME} from the environment)')
        if spec.mesh is not None:
            return ('mesh', f'your mesh file {spec.mesh}',
                    'repair the file (or set units:/size: if only the scale is wrong)')
        return ('shape', 'the procedural shape', 'change the shape parameters')
    if stage == 'coarse':
        return ('coarse', 'the coarse model dftc_ros generated from your mesh (not your file)',
                'change coarse.target_faces (e.g. halve or double it) or '
                'coarse.min_radius_ratio, and prepare again')
    return ('sphere_tree', 'the sphere tree dftc_ros built for your mesh (not your file)',
            'change sphere_tree (depth, branching, surface_samples) or method: octree')


def _stage(spec: ObjectSpec, where: str, stage: str, run: Callable):
    try:
        return run()
    except DftcError as error:
        if not where or isinstance(error, ObjectPreparationError):
            raise
        field, whose, fix = _whose(spec, stage)
        defect = str(error)
        if isinstance(error, MeshError) and whose.endswith(str(error.source)):
            # the loader's own fix for this defect replaces the generic one, the path once
            defect = error.defect
            hint = (error.hint or '').replace('the defect is in this file: ', '', 1)
            fix = hint or fix
        raise ObjectPreparationError(
            f'{where} ({spec.name}), field {field}', _STAGE_NAMES[stage],
            f'the defect is in {whose}: {defect}; fix: {fix}') from None


def prepare_object(spec: ObjectSpec, needs_tree: bool = True,
                   cache: Optional[PreparedCache] = None, where: str = '',
                   progress: Optional[Callable[[float, str], None]] = None) -> PreparedObject:
    """Run (or load) every offline stage the object needs.

    Static and kinematic objects still get a coarse model: its surface vertices carry the
    sphere associations and receive forces like any other object's. where: the object's
    place in its scene ('scene.yaml: objects[1]'); then a failing stage raises
    :class:`ObjectPreparationError` naming it, the field, whose mesh is at fault and the fix.
    progress: optional ``progress(fraction, text)`` for a progress bar (see dftc_ros.progress).
    """
    cache = cache if cache is not None else PreparedCache()
    stages: Dict[str, StageResult] = {}

    def report(fraction, text):
        if progress is not None:
            progress(fraction, f'{spec.name}: {text}')

    report(0.0, 'dense mesh')
    dense = _stage(spec, where, 'dense', lambda: prepare_dense(spec, cache, stages))
    report(0.0, 'coarse model')
    coarse = _stage(spec, where, 'coarse', lambda: prepare_coarse(dense, spec, cache, stages))
    tree = None
    tree_notes: list = []
    if needs_tree:
        report(0.0, 'sphere tree')
        tree = _stage(spec, where, 'tree', lambda: prepare_tree(dense, coarse, spec, cache,
                                                                stages, report, tree_notes))
    unit_hint = large_extent_hint(spec, dense)
    attention = tuple(tree_notes) + ((unit_hint,) if unit_hint else ())
    if attention:
        coarse = replace(coarse, notes=tuple(coarse.notes) + attention)
    report(1.0, 'done')
    kernels = stages.pop('_kernels', StageResult(0.0, False)).seconds
    return PreparedObject(spec, dense, coarse, tree, stages, kernels, attention)


#: Largest extent (m) of a mesh file read in metres above which preparation notes that the
#: file may be in another unit (a 60 mm part read as 60 m is inside the accepted range).
LARGE_EXTENT_HINT_M = 10.0


def large_extent_hint(spec: ObjectSpec, dense: DenseMesh) -> str:
    """Return a note when a mesh file read at scale 1 is larger than LARGE_EXTENT_HINT_M ('')."""
    if spec.mesh is None or spec.size is not None or spec.scale != 1.0:
        return ''
    extent = float(np.ptp(dense.vertices, axis=0).max())
    if extent <= LARGE_EXTENT_HINT_M:
        return ''
    return (f'{spec.mesh}: largest extent {extent:.4g} m, read in metres; if the file is in '
            "another unit set the object's units: (mm, cm, inch) or size: (largest extent, m)")


def check_mesh_files(scene) -> None:
    """Refuse a scene naming a mesh file that does not exist, before any object is built.

    Raise ObjectPreparationError (scene file, object, field mesh, the resolved path, the fix),
    so a wrong path in the last object does not cost the minutes of the others' trees first.
    """
    for i, spec in enumerate(scene.objects):
        if spec.mesh is not None and not Path(spec.mesh).is_file():
            _stage(spec, f'{scene.path}: objects[{i}]', 'dense',
                   lambda: mesh_from_spec(spec.mesh, None, spec.scale, spec.size))


#: How deep (a share of its largest extent) a body may start inside the ground plane.
GROUND_START_TOLERANCE = 0.01


def check_ground_clearance(scene, prepared) -> None:
    """Refuse a scene whose moving body starts inside its ground plane.

    The ground is a penalty spring per coarse vertex, so a deformable or rigid body placed
    deeper in it than GROUND_START_TOLERANCE of its largest extent would be thrown out with
    the energy of every compressed spring (a body 24 mm deep leaves at metres per second).
    Kinematic and static bodies feel no ground and are not checked. Raise SceneError naming
    the scene file, the object's pose.position, the depth and the lowest position that fits.
    """
    from dftc_ros.core.errors import SceneError
    from dftc_ros.core.plan import pose_matrix

    ground = scene.ground
    if ground is None:
        return
    normal = np.asarray(ground.normal, dtype=np.float64)
    for i, (spec, prep) in enumerate(zip(scene.objects, prepared)):
        if spec.kind not in ('deformable', 'rigid'):
            continue
        vertices = prep.dense.vertices
        world = vertices @ pose_matrix(spec.pose.orientation).T + np.asarray(
            spec.pose.position, dtype=np.float64)
        depth = ground.height - float((world @ normal).min())
        extent = float(np.ptp(vertices, axis=0).max())
        if depth > GROUND_START_TOLERANCE * extent:
            position = np.asarray(spec.pose.position, dtype=np.float64) + depth * normal
            raise SceneError(
                scene.path, f'objects[{i}].pose.position ({spec.name})',
                f'the {spec.kind} body starts {depth * 1e3:.3g} mm inside the ground plane '
                f'(height {ground.height:g} m) and would be thrown out of it',
                list(spec.pose.position),
                'a position with the body above the ground, e.g. '
                f'{[round(float(c), 6) for c in position]}')
