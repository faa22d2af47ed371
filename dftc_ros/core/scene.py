"""Scene files: what objects exist, how they are built, simulated and allowed to collide.

A scene is a YAML mapping (see ``config/default.yaml`` for a commented example)::

    name: two_blobs
    time_step: 0.001            # s, one physics cycle
    gravity: [0, 0, -9.81]      # m/s^2
    ground: {height: 0.0, stiffness: 2.0e4, damping: 20.0}   # or null / omitted
    contact: {stiffness: auto, damping: auto}                # penalty: auto or N/m, N s/m
    collision: {deadline: 0.001, pairs: all}
    objects:
      - name: left
        shape: {type: blob, radius: 0.05, seed: 1}           # or mesh: path/to/file.obj
        kind: deformable                                     # rigid | kinematic | static
        pose: {position: [-0.06, 0, 0.1], orientation: [0, 0, 0, 1]}
        velocity: {linear: [0.5, 0, 0]}
        material: {youngs_modulus: 5.0e4, poisson_ratio: 0.3, density: 1000}
        coarse: {method: lattice, cells: 10}    # or {method: tetgen, target_faces: 800}

Every key is checked: unknown keys are errors, numbers must lie in the documented range, and
each error names the file, the field path (``objects[1].material.poisson_ratio``), the
offending value and what is allowed. Relative mesh paths are resolved against the scene file;
``${NAME}`` in a mesh path is replaced by the environment variable ``NAME`` (with
``${NAME:-default}`` for a fallback), so shipped scenes can point at model folders elsewhere.
"""

from dataclasses import dataclass, field, fields
import math
import os
from pathlib import Path
import re
from typing import Any, Dict, List, Optional, Tuple, Union

from dftc_ros.core.coarse.coarse import CoarseParams
from dftc_ros.core.errors import ParameterRangeError, SceneError
from dftc_ros.core.physics.ground import GroundPlane
from dftc_ros.core.physics.material import Material
from dftc_ros.core.resources import first_problem, LIMIT_RANGES, ResourceLimits

KINDS = ('deformable', 'rigid', 'kinematic', 'static')
INTEGRATORS = ('rk4', 'symplectic', 'implicit')
TREE_UPDATES = ('heuristic', 'conservative')
BUDGET_MODES = ('wall', 'tests')
STEERINGS = ('rigid_links', 'barycentric')
TREE_BUILDS = ('auto', 'always')
#: ``units:`` of an object's mesh file: metres per file unit.
UNITS = {'mm': 1e-3, 'cm': 1e-2, 'm': 1.0, 'inch': 0.0254}
_NAME = re.compile(r'^[A-Za-z][A-Za-z0-9_]{0,62}$')
_ENV = re.compile(r'\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^}]*))?\}')


@dataclass(frozen=True)
class Pose:
    """position: (3,) metres, world frame; orientation: unit quaternion (x, y, z, w)."""

    position: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: Tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Twist:
    """linear: (3,) m/s; angular: (3,) rad/s, world frame."""

    linear: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular: Tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Motion:
    """Scripted constant-twist motion of a kinematic body between ``start`` and ``stop`` (s).

    Used when no pose command arrives (the demo, reports); a pose topic overrides it.
    """

    twist: Twist = field(default_factory=Twist)
    start: float = 0.0
    stop: float = math.inf


@dataclass(frozen=True)
class ContactParams:
    """Penalty response between objects: stiffness N/m, damping N s/m along the normal.

    'auto' (the default) derives each pair's value from its materials, sphere sizes, masses and
    the time step (dftc_ros.core.collision.contact_model); a number is used as given.
    """

    stiffness: Union[str, float] = 'auto'
    damping: Union[str, float] = 'auto'


@dataclass(frozen=True)
class CollisionParams:
    """deadline: s per collision query. budget_mode: 'wall' (seconds) or 'tests' (count).

    test_budget: sphere tests per query in 'tests' mode. tree_update: 'heuristic' (the
    paper's) or 'conservative' (always covers the deformed surface). pairs: None for every
    pair that can move, else the explicit list of (name, name) pairs that may collide.
    """

    deadline: float = 1.0e-3
    budget_mode: str = 'wall'
    test_budget: int = 100000
    tree_update: str = 'heuristic'
    pairs: Optional[Tuple[Tuple[str, str], ...]] = None


_MATERIAL_DEFAULTS = {'youngs_modulus': 5.0e4, 'poisson_ratio': 0.3, 'density': 1000.0,
                      'damping_phi': 0.0, 'damping_psi': 2.0}


@dataclass(frozen=True)
class ObjectSpec:
    """One scene object. Exactly one of ``mesh`` (absolute path) and ``shape`` is set.

    steering: how a deformable object's dense mesh follows its coarse mesh: 'rigid_links'
    (the paper's Sec. 3.1-3.2) or 'barycentric' (embedding in the containing tet: smoother
    under large deformation, see ``dftc report steering``). scale: metres per mesh unit (the
    scene's ``scale`` times its ``units``); size: when set, the mesh is scaled uniformly so its
    largest extent is ``size`` metres (scale is then unused).
    """

    name: str
    kind: str
    mesh: Optional[str] = None
    shape: Optional[Dict[str, Any]] = None
    scale: float = 1.0
    size: Optional[float] = None
    pose: Pose = field(default_factory=Pose)
    velocity: Twist = field(default_factory=Twist)
    material: Material = field(default_factory=lambda: Material(**_MATERIAL_DEFAULTS))
    integrator: str = 'rk4'
    steering: str = 'rigid_links'
    coarse: CoarseParams = field(default_factory=CoarseParams)
    sphere_tree: Dict[str, Any] = field(default_factory=dict)
    fixed_below: Optional[float] = None
    motion: Optional[Motion] = None


@dataclass(frozen=True)
class Scene:
    """A validated scene; ``path`` is the file it came from (or '<memory>')."""

    name: str
    path: str
    time_step: float
    duration: float
    gravity: Tuple[float, float, float]
    ground: Optional[GroundPlane]
    contact: ContactParams
    collision: CollisionParams
    objects: Tuple[ObjectSpec, ...]
    description: str = ''
    limits: ResourceLimits = field(default_factory=ResourceLimits)

    def object_named(self, name: str) -> ObjectSpec:
        for spec in self.objects:
            if spec.name == name:
                return spec
        raise KeyError(name)

    def collision_pairs(self) -> List[Tuple[int, int]]:
        """List the index pairs (i < j) that may collide.

        The scene's explicit list, or else every pair of which at least one object can move
        (two static or kinematic bodies never get forces).
        """
        passive = ('static', 'kinematic')
        if self.collision.pairs is not None:
            index = {spec.name: i for i, spec in enumerate(self.objects)}
            return sorted({tuple(sorted((index[a], index[b]))) for a, b in self.collision.pairs})
        pairs = []
        for i, a in enumerate(self.objects):
            for j in range(i + 1, len(self.objects)):
                if a.kind in passive and self.objects[j].kind in passive:
                    continue
                pairs.append((i, j))
        return pairs


# ----------------------------------------------------------------------------- validation

class _Checker:
    """Reads one mapping with field-path-aware errors."""

    def __init__(self, path: str):
        self.path = path

    def fail(self, where: str, problem: str, value=None, expected: str = ''):
        raise SceneError(self.path, where or '(top level)', problem, value, expected)

    def mapping(self, value, where: str, allowed) -> Dict[str, Any]:
        if value is None:
            return {}
        if not isinstance(value, dict):
            self.fail(where, 'must be a mapping', value, 'keys ' + ', '.join(allowed))
        unknown = sorted(set(value) - set(allowed))
        if unknown:
            self.fail(f'{where}.{unknown[0]}' if where else unknown[0], 'unknown key', None,
                      'one of ' + ', '.join(allowed))
        return value

    def number(self, value, where: str, low: float, high: float, low_open=False,
               high_open=False, integer=False, unit: str = ''):
        kind = 'an integer' if integer else 'a number'
        interval = ('(' if low_open else '[') + f'{low:g}, {high:g}' + (')' if high_open else ']')
        expected = f'{kind} in {interval}' + (f' {unit}' if unit else '')
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            if isinstance(value, str):
                try:
                    value = float(value)  # YAML 1.1 reads 5e4 (no dot) as a string
                except ValueError:
                    self.fail(where, 'is not a number', value, expected)
            else:
                self.fail(where, 'is not a number', value, expected)
        if integer and float(value) != int(value):
            self.fail(where, 'is not an integer', value, expected)
        if not math.isfinite(value):
            self.fail(where, 'must be finite', value, expected)
        too_low = value <= low if low_open else value < low
        too_high = value >= high if high_open else value > high
        if too_low or too_high:
            self.fail(where, 'out of range', value, expected)
        return int(value) if integer else float(value)

    def vector(self, value, where: str, size: int, bound: float, unit: str = ''):
        if not isinstance(value, (list, tuple)) or len(value) != size:
            self.fail(where, f'must be a list of {size} numbers', value)
        return tuple(self.number(v, f'{where}[{i}]', -bound, bound, unit=unit)
                     for i, v in enumerate(value))

    def choice(self, value, where: str, options):
        if value not in options:
            self.fail(where, 'unknown value', value, 'one of ' + ', '.join(options))
        return value

    def text(self, value, where: str):
        if not isinstance(value, str):
            self.fail(where, 'must be a string', value)
        return value


def _pose(c: _Checker, raw, where: str) -> Pose:
    raw = c.mapping(raw, where, ('position', 'orientation'))
    position = c.vector(raw.get('position', (0, 0, 0)), f'{where}.position', 3, 1e4, 'm')
    q = c.vector(raw.get('orientation', (0, 0, 0, 1)), f'{where}.orientation', 4, 2.0)
    norm = math.sqrt(sum(v * v for v in q))
    if abs(norm - 1.0) > 1e-3:
        c.fail(f'{where}.orientation', 'is not a unit quaternion (x, y, z, w)', list(q),
               'norm 1 within 1e-3')
    return Pose(position, tuple(v / norm for v in q))


def _twist(c: _Checker, raw, where: str) -> Twist:
    raw = c.mapping(raw, where, ('linear', 'angular'))
    return Twist(c.vector(raw.get('linear', (0, 0, 0)), f'{where}.linear', 3, 1e3, 'm/s'),
                 c.vector(raw.get('angular', (0, 0, 0)), f'{where}.angular', 3, 1e3, 'rad/s'))


def _material(c: _Checker, raw, where: str) -> Material:
    """Read a material mapping.

    Keys: youngs_modulus (Pa), poisson_ratio, density (kg/m^3), damping_phi and damping_psi
    (Pa s: the O'Brien-Hodgins viscosities of volume change and of shear).
    """
    raw = c.mapping(raw, where, list(_MATERIAL_DEFAULTS))
    d = _MATERIAL_DEFAULTS
    return Material(
        youngs_modulus=c.number(raw.get('youngs_modulus', d['youngs_modulus']),
                                f'{where}.youngs_modulus', 1e2, 1e12, unit='Pa'),
        poisson_ratio=c.number(raw.get('poisson_ratio', d['poisson_ratio']),
                               f'{where}.poisson_ratio', 0.0, 0.5, high_open=True),
        density=c.number(raw.get('density', d['density']), f'{where}.density', 1.0, 1e5,
                         unit='kg/m^3'),
        damping_phi=c.number(raw.get('damping_phi', d['damping_phi']),
                             f'{where}.damping_phi', 0.0, 1e6, unit='Pa s'),
        damping_psi=c.number(raw.get('damping_psi', d['damping_psi']),
                             f'{where}.damping_psi', 0.0, 1e6, unit='Pa s'),
        source=f'{c.path}: {where}')


def _dataclass_section(c: _Checker, raw, where: str, cls):
    names = [f.name for f in fields(cls)]
    raw = c.mapping(raw, where, names)
    try:
        return cls(**raw)
    except ParameterRangeError as error:
        problem = ('unknown value' if error.expected.startswith('one of ')
                   else 'out of range')
        c.fail(f'{where}.{error.field}', problem, error.value, error.expected)
    except (TypeError, ValueError) as error:
        c.fail(where, str(error), raw)


def _tree_section(c: _Checker, raw, where: str) -> Dict[str, Any]:
    """Check sphere-tree keys: ``method``, ``build`` and the builder's TreeParams fields.

    build: 'auto' (a tree only for objects in a collision pair) or 'always'.
    """
    from dftc_ros.core.spheretree.build import METHODS, TreeParams

    names = [f.name for f in fields(TreeParams)]
    raw = dict(c.mapping(raw, where, ['method', 'build'] + names))
    method = c.choice(raw.pop('method', 'medial'), f'{where}.method', METHODS)
    build = c.choice(raw.pop('build', 'auto'), f'{where}.build', TREE_BUILDS)
    params = _dataclass_section(c, raw, where, TreeParams)
    section = {name: getattr(params, name) for name in names if name in raw}
    section['method'] = method
    if build != 'auto':
        section['build'] = build
    return section


def _resolve_mesh_path(c: _Checker, raw, where: str, base: Path) -> str:
    text = c.text(raw, where)

    def substitute(match):
        value = os.environ.get(match.group(1))
        if value is None:
            if match.group(2) is None:
                c.fail(where, f'environment variable {match.group(1)} is not set', raw)
            value = match.group(2)
        return value

    path = Path(_ENV.sub(substitute, text)).expanduser()
    if not path.is_absolute():
        path = base / path
    return str(path.resolve())


def _shape(c: _Checker, raw, where: str) -> Dict[str, Any]:
    """Check a procedural shape: its type, and each parameter against its range."""
    from dftc_ros.core.mesh.shapes import SHAPE_PARAMETERS

    if not isinstance(raw, dict):
        c.fail(where, 'must be a mapping', raw, "keys type and the shape's parameters")
    kind = c.choice(raw.get('type'), f'{where}.type', sorted(SHAPE_PARAMETERS))
    table = SHAPE_PARAMETERS[kind]
    c.mapping(raw, where, ['type'] + list(table))
    shape: Dict[str, Any] = {'type': kind}
    for name, (low, high, integer, length) in table.items():
        if name not in raw:
            continue
        field_path = f'{where}.{name}'
        if length is None:
            shape[name] = c.number(raw[name], field_path, low, high, integer=integer,
                                   unit='' if integer else 'm')
        else:
            if not isinstance(raw[name], (list, tuple)) or len(raw[name]) != length:
                c.fail(field_path, f'must be a list of {length} numbers', raw[name])
            shape[name] = [c.number(v, f'{field_path}[{i}]', low, high, unit='m')
                           for i, v in enumerate(raw[name])]
    if kind == 'torus':
        major = shape.get('major_radius', 0.1)
        minor = shape.get('minor_radius', 0.035)
        if minor >= major:
            c.fail(f'{where}.minor_radius', 'must be below major_radius (the tube would '
                   'self-intersect)', minor, f'< {major:g} m')
    return shape


def _limits(c: _Checker, raw) -> ResourceLimits:
    """Read the ``limits`` section: the largest builds the scene may ask for."""
    raw = c.mapping(raw, 'limits', list(LIMIT_RANGES))
    defaults = ResourceLimits()
    values = {}
    for name, (low, high, integer) in LIMIT_RANGES.items():
        values[name] = c.number(raw.get(name, getattr(defaults, name)), f'limits.{name}',
                                low, high, integer=integer)
    return ResourceLimits(**values)


def _scale_and_size(c: _Checker, raw, where: str):
    """Read ``scale`` (factor), ``units`` (mm, cm, m, inch) and ``size`` (largest extent, m).

    Returns (metres per mesh unit, size or None). size fixes the scale itself, so it cannot
    be combined with scale or units.
    """
    scale = c.number(raw.get('scale', 1.0), f'{where}.scale', 0.0, 1e4, low_open=True)
    units = c.choice(raw.get('units', 'm'), f'{where}.units', list(UNITS))
    size = None
    if raw.get('size') is not None:
        for other in ('scale', 'units'):
            if other in raw:
                c.fail(f'{where}.size', f'sets the scale itself: give size or {other}, not '
                       'both', raw['size'])
        size = c.number(raw['size'], f'{where}.size', 1e-3, 100.0, unit='m (largest extent)')
    return scale * UNITS[units], size


def _object(c: _Checker, raw, where: str, base: Path, default_integrator: str) -> ObjectSpec:
    allowed = ('name', 'mesh', 'shape', 'scale', 'units', 'size', 'kind', 'pose', 'velocity',
               'material', 'integrator', 'steering', 'coarse', 'sphere_tree', 'fixed_below',
               'motion')
    raw = c.mapping(raw, where, allowed)
    name = c.text(raw.get('name'), f'{where}.name')
    if not _NAME.match(name):
        c.fail(f'{where}.name', 'is not a valid object name', name,
               'a letter then letters, digits or _ (it becomes a ROS namespace)')
    if ('mesh' in raw) == ('shape' in raw):
        c.fail(where, 'needs exactly one of mesh (a file) and shape (procedural)')
    mesh = shape = None
    if 'mesh' in raw:
        mesh = _resolve_mesh_path(c, raw['mesh'], f'{where}.mesh', base)
    else:
        shape = _shape(c, raw['shape'], f'{where}.shape')
    kind = c.choice(raw.get('kind', 'deformable'), f'{where}.kind', KINDS)
    motion = None
    if 'motion' in raw:
        if kind != 'kinematic':
            c.fail(f'{where}.motion', 'only kinematic objects follow a scripted motion', kind)
        m = c.mapping(raw['motion'], f'{where}.motion', ('linear', 'angular', 'start', 'stop'))
        twist = _twist(c, {k: m[k] for k in ('linear', 'angular') if k in m},
                       f'{where}.motion')
        start = c.number(m.get('start', 0.0), f'{where}.motion.start', 0.0, 1e6, unit='s')
        stop = c.number(m.get('stop', 1e6), f'{where}.motion.stop', start, 1e6, unit='s')
        motion = Motion(twist, start, stop)
    fixed_below = None
    if raw.get('fixed_below') is not None:
        if kind != 'deformable':
            c.fail(f'{where}.fixed_below', 'only deformable objects have fixed vertices', kind)
        fixed_below = c.number(raw['fixed_below'], f'{where}.fixed_below', -1e4, 1e4, unit='m')
    scale, size = _scale_and_size(c, raw, where)
    return ObjectSpec(
        name=name, kind=kind, mesh=mesh, shape=shape, scale=scale, size=size,
        pose=_pose(c, raw.get('pose'), f'{where}.pose'),
        velocity=_twist(c, raw.get('velocity'), f'{where}.velocity'),
        material=_material(c, raw.get('material'), f'{where}.material'),
        integrator=c.choice(raw.get('integrator', default_integrator), f'{where}.integrator',
                            INTEGRATORS),
        steering=c.choice(raw.get('steering', 'rigid_links'), f'{where}.steering', STEERINGS),
        coarse=_dataclass_section(c, raw.get('coarse'), f'{where}.coarse', CoarseParams),
        sphere_tree=_tree_section(c, raw.get('sphere_tree'), f'{where}.sphere_tree'),
        fixed_below=fixed_below, motion=motion)


def scene_from_mapping(raw, path: str = '<memory>') -> Scene:
    """Validate a parsed scene mapping; ``path`` names it in errors and anchors mesh paths."""
    c = _Checker(path)
    allowed = ('name', 'description', 'time_step', 'duration', 'gravity', 'ground', 'contact',
               'collision', 'integrator', 'objects', 'limits')
    raw = c.mapping(raw, '', allowed)
    base = Path(path).parent if path != '<memory>' else Path.cwd()
    name = c.text(raw.get('name', Path(path).stem), 'name')
    integrator = c.choice(raw.get('integrator', 'rk4'), 'integrator', INTEGRATORS)
    ground = None
    if raw.get('ground') is not None:
        g = c.mapping(raw['ground'], 'ground', ('height', 'stiffness', 'damping'))
        d = GroundPlane()
        ground = GroundPlane(
            height=c.number(g.get('height', d.height), 'ground.height', -1e4, 1e4, unit='m'),
            stiffness=c.number(g.get('stiffness', d.stiffness), 'ground.stiffness', 1.0, 1e10,
                               unit='N/m'),
            damping=c.number(g.get('damping', d.damping), 'ground.damping', 0.0, 1e8,
                             unit='N s/m'))
    k = c.mapping(raw.get('contact'), 'contact', ('stiffness', 'damping'))
    stiffness = k.get('stiffness', ContactParams.stiffness)
    damping = k.get('damping', ContactParams.damping)
    contact = ContactParams(
        stiffness=stiffness if stiffness == 'auto' else c.number(
            stiffness, 'contact.stiffness', 0.0, 1e10, low_open=True, unit="N/m (or 'auto')"),
        damping=damping if damping == 'auto' else c.number(
            damping, 'contact.damping', 0.0, 1e8, unit="N s/m (or 'auto')"))
    col = c.mapping(raw.get('collision'), 'collision',
                    ('deadline', 'budget_mode', 'test_budget', 'tree_update', 'pairs'))
    raw_objects = raw.get('objects')
    if not isinstance(raw_objects, list) or not raw_objects:
        c.fail('objects', 'must be a non-empty list of objects', raw_objects)
    objects = tuple(_object(c, o, f'objects[{i}]', base, integrator)
                    for i, o in enumerate(raw_objects))
    names = [o.name for o in objects]
    for i, n in enumerate(names):
        if n in names[:i]:
            c.fail(f'objects[{i}].name', 'duplicate object name', n)
    limits = _limits(c, raw.get('limits'))
    problem = first_problem(objects, limits)  # sizes estimated before any work starts
    if problem is not None:
        index, where, text, expected = problem
        c.fail(f'objects[{index}].{where}', text, None, expected)
    pairs = None
    raw_pairs = col.get('pairs', 'all')
    if raw_pairs != 'all':
        if not isinstance(raw_pairs, list):
            c.fail('collision.pairs', 'must be "all" or a list of [name, name] pairs', raw_pairs)
        parsed = []
        for i, pair in enumerate(raw_pairs):
            if (not isinstance(pair, (list, tuple)) or len(pair) != 2
                    or pair[0] == pair[1]):
                c.fail(f'collision.pairs[{i}]', 'must be two different object names', pair)
            for n in pair:
                if n not in names:
                    c.fail(f'collision.pairs[{i}]', 'names an unknown object', n,
                           'one of ' + ', '.join(names))
            parsed.append((pair[0], pair[1]))
        pairs = tuple(parsed)
    d = CollisionParams()
    collision = CollisionParams(
        deadline=c.number(col.get('deadline', d.deadline), 'collision.deadline', 1e-6, 10.0,
                          unit='s'),
        budget_mode=c.choice(col.get('budget_mode', d.budget_mode), 'collision.budget_mode',
                             BUDGET_MODES),
        test_budget=c.number(col.get('test_budget', d.test_budget), 'collision.test_budget', 1,
                             1e12, integer=True),
        tree_update=c.choice(col.get('tree_update', d.tree_update), 'collision.tree_update',
                             TREE_UPDATES),
        pairs=pairs)
    return Scene(
        name=name, path=path,
        description=c.text(raw.get('description', ''), 'description'),
        time_step=c.number(raw.get('time_step', 1e-3), 'time_step', 1e-6, 0.1, unit='s'),
        duration=c.number(raw.get('duration', 2.0), 'duration', 0.0, 1e6, low_open=True,
                          unit='s'),
        gravity=c.vector(raw.get('gravity', (0, 0, -9.81)), 'gravity', 3, 1e3, 'm/s^2'),
        ground=ground, contact=contact, collision=collision, objects=objects, limits=limits)


def load_scene(path) -> Scene:
    """Read and validate a scene YAML file (errors name the file and field)."""
    import yaml

    path = Path(path)
    if not path.exists():
        raise SceneError(str(path), '(file)', 'does not exist')
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise SceneError(str(path), '(file)', f'is not valid YAML: {error}') from None
    return scene_from_mapping(raw, str(path.resolve()))


def config_dir() -> Path:
    """Return the scene folder: the source tree's ``config/``, else the installed share."""
    here = Path(__file__).resolve().parent.parent.parent / 'config'
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('dftc_ros')) / 'config'
    except Exception:  # no ament index (plain pip install): fall back to the prefix
        import sys
        return Path(sys.prefix) / 'share' / 'dftc_ros' / 'config'


def find_scene(name_or_path: str) -> Path:
    """Find a scene by path, or by name among the shipped scenes (``default.yaml``)."""
    candidate = Path(name_or_path).expanduser()
    if candidate.suffix in ('.yaml', '.yml') or candidate.exists():
        return candidate
    shipped = config_dir() / f'{name_or_path}.yaml'
    if shipped.exists():
        return shipped
    available = sorted(p.stem for p in config_dir().glob('*.yaml')
                       if not p.stem.endswith('_params'))
    raise SceneError(name_or_path, '(scene)', 'no such scene file or shipped scene',
                     expected='a .yaml path or one of ' + ', '.join(available))
