"""The scenario parameters of SPEC §4, their validation, and the derived physical quantities.

Parameters are a nested tree addressed by dotted names (`gas.density`), exactly the names a ROS 2
params file uses under `particle_sim: ros__parameters:`. `PARAMETERS` describes every leaf once
(type, default, unit, range, whether it may change at run time); the node declares its ROS
parameters from it and the headless CLI validates `--set` overrides with it.

Derived quantities (thesis Tables 3-1 and 3-2, SPEC §3) are computed in one place, `Scenario`:

- SRM: nu = eps a U_w (eps is the inverse wall Reynolds number), rho_f = mu / nu.
- BV: Re = V / (2 pi kappa) (eq. 3.29), nu = U a / Re, rho_f = mu / nu.
- `gas.density` > 0 overrides the derived rho_f (e.g. the "SRM gas" reading of the BV case,
  rho_f = 0.3 kg/m^3); the flow field itself depends only on the nondimensional numbers.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

VIRTUAL_MASS_COEFFICIENT = 0.5  # C_m for a sphere, thesis eq. 2.38-2.39
CONTACTS = ('centre', 'surface')  # walls.contact
WALLS = ('side', 'headwall')  # boundaries with a wall model (the exit plane always escapes)
WALL_MODELS = ('stick', 'rebound', 'escape')
LEGACY_CONTACT = {'center': 'centre', 'surface': 'surface'}  # wall_contact -> walls.contact


@dataclass(frozen=True)
class ParameterSpec:
    """One leaf of the parameter tree: its type, default, unit and admissible values."""

    name: str
    default: Any
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    runtime: bool = False  # may change while the node runs


def _p(name, default, description, unit='', low=None, high=None, choices=(), runtime=False):
    return ParameterSpec(name, default, description, unit, low, high, tuple(choices), runtime)


PARAMETERS: tuple[ParameterSpec, ...] = (
    _p('chamber', 'bv', 'chamber flow model', choices=('bv', 'srm')),
    _p('chamber_radius', 0.1, 'chamber radius a', 'm', 1e-4, 10.0),
    _p('length_ratio', 5.0, 'chamber length over radius L/a', '', 0.1, 200.0),
    _p('bv.inlet_velocity', 50.0, 'BV oxidizer injection velocity U (0: still gas)', 'm/s',
       0.0, 1e4),
    _p('bv.kappa', 0.05, 'BV geometric inflow parameter kappa (eq. 3.25)', '', 1e-4, 1.0),
    _p('bv.vortex_reynolds', 250.0, 'BV vortex Reynolds number V (eq. 3.29)', '', 1.0, 1e5),
    _p('srm.wall_velocity', 1.0, 'SRM sidewall injection velocity U_w (0: still gas)', 'm/s',
       0.0, 1e3),
    _p('srm.epsilon', 0.001, 'SRM inverse wall Reynolds number eps = nu/(a U_w)', '', 0.0, 0.1),
    _p('srm.flow', 'viscous', 'SRM mean flow: viscous Majdalani-Akiki or inviscid Taylor-Culick',
       choices=('viscous', 'taylor_culick')),
    _p('gas.viscosity', 3.0e-5, 'gas dynamic viscosity mu', 'Pa s', 1e-7, 1.0),
    _p('gas.density', 0.0, 'gas density rho_f; 0.0 = derived from the chamber Reynolds number',
       'kg/m^3', 0.0, 1e4),
    _p('particle.diameter', 25.0e-6, 'default particle diameter D for requests', 'm', 1e-8, 1e-2),
    _p('particle.density_ratio', 100.0, 'default particle-to-gas density ratio rho_p/rho_f', '',
       1e-3, 1e7),
    _p('forces.drag', True, 'Stokes/Schiller-Naumann drag (eq. 2.20)', runtime=True),
    _p('forces.drag_law', 'schiller_naumann', 'drag factor f: Stokes (f=1) or Schiller-Naumann '
       '(eq. 2.23)', choices=('stokes', 'schiller_naumann'), runtime=True),
    _p('forces.faxen', True, 'Faxen correction (eq. 2.24)', runtime=True),
    _p('forces.virtual_mass', True, 'virtual mass, C_m = 0.5 (eq. 2.41)', runtime=True),
    _p('forces.pressure_gradient', True, 'pressure gradient and shear term (eq. 2.56-2.57)',
       runtime=True),
    _p('forces.saffman', True, 'Saffman lift (eq. 2.48)', runtime=True),
    _p('forces.gravity', True, 'buoyancy-corrected gravity', runtime=True),
    _p('gravity', [0.0, 0.0, -9.81], 'gravitational acceleration in the chamber frame', 'm/s^2',
       -1e3, 1e3, runtime=True),
    _p('walls.contact', 'centre', 'contact with a wall by the particle centre (r = r_wall, '
       'z = 0) or its surface (r = r_wall - D/2, z = D/2)', choices=CONTACTS, runtime=True),
    _p('wall_contact', 'center', 'older name of walls.contact (center = centre): surface here '
       'at start, or any change at run time, sets walls.contact', choices=('center', 'surface'),
       runtime=True),
    _p('walls.max_rebounds', 100, 'rebounds after which a particle sticks (the Zeno guard)', '',
       0, 1_000_000, runtime=True),
    *(spec for wall in WALLS for spec in (
        _p(f'walls.{wall}.model', 'stick', f'what the {wall} wall does to a particle that '
           'touches it: stick (removed there), rebound or escape (removed, nothing deposited)',
           choices=WALL_MODELS, runtime=True),
        _p(f'walls.{wall}.restitution', 1.0, f'rebound at the {wall} wall: normal velocity '
           'reversed and scaled by e', '', 0.0, 1.0, runtime=True),
        _p(f'walls.{wall}.friction', 0.0, f'rebound at the {wall} wall: tangential velocity '
           'scaled by 1 - mu', '', 0.0, 1.0, runtime=True))),
    _p('hot_spots.axial_bins', 50, 'side-wall hot-spot map: bins in z over the chamber length',
       '', 1, 10000),
    _p('hot_spots.radial_bins', 20, 'headwall hot-spot map: bins in r over the wall radius', '',
       1, 10000),
    _p('hot_spots.azimuthal_bins', 36, 'hot-spot maps: bins in theta over the circumference',
       '', 1, 10000),
    _p('wall_radius_ratio', 1.0, 'r_wall / a: the radius counted as reaching the wall (the BV '
       'no-slip layer stops heavy particles just short of r = a; the studies use 0.99)', '',
       0.5, 1.0),
    _p('tolerance', 1.0e-9, 'per-step error bound of the tracer, nondimensional: positions by '
       'a, velocities by the chamber velocity scale (U or U_w)', '', 1e-13, 1e-1, runtime=True),
    _p('max_step', 1.0e-2, 'cap on a particle\'s integration step', 's', 1e-9, 1.0,
       runtime=True),
    _p('step_fraction', 0.0, 'optional extra step bound as a fraction of the local flow time '
       '1/|grad u| (0 = none: the error control sets the step)', '', 0.0, 1.0, runtime=True),
    _p('publish_rate', 30.0, 'tick and PointCloud2 publication rate', 'Hz', 0.1, 1000.0,
       runtime=True),
    _p('real_time_factor', 0.01, 'simulated seconds per wall-clock second (slow motion: a BV '
       'particle lives ~55 ms of simulated time, ~5 s on screen at 0.01)', '', 1e-9, 1e3,
       runtime=True),
    _p('max_particles', 200000, 'cap on live particles', '', 1, 10_000_000, runtime=True),
    _p('max_request_count', 100000, 'cap on particles per injection request', '', 1, 10_000_000,
       runtime=True),
    _p('trail_length', 50, 'points per particle trail', '', 0, 10000, runtime=True),
    _p('markers.max_particles', 5000, 'particle spheres drawn (sampled evenly)', '', 0, 1_000_000,
       runtime=True),
    _p('markers.rate', 10.0, 'MarkerArray publication rate', 'Hz', 0.01, 1000.0, runtime=True),
    _p('frame_id', 'chamber', 'frame of published positions'),
    _p('parent_frame', 'world', 'parent of frame_id in the identity transform on /tf_static'),
    _p('seed', 0, 'random seed for injection jitter', '', 0, 2**31 - 1),
    _p('record.mcap', '', 'MCAP output path; empty = off'),
    _p('record.rrd', '', 'Rerun .rrd output path, or the rerun+http://HOST:PORT/proxy URL of a '
       'running viewer to stream to; empty = off'),
    _p('record.web_port', 0, "serve Rerun's web viewer on http://localhost:PORT (its gRPC stream "
       'on PORT + 1); 0 = off', '', 0, 65534),
    _p('record.bag', '', 'rosbag2 bag directory (metadata.yaml + split .mcap files); empty = off'),
    _p('record.max_bag_size', 0, 'split the bag before a file\'s messages pass this many bytes '
       '(0 = never)', 'bytes', 0, 2**62),
    _p('record.max_bag_duration', 0.0, 'split the bag when a file spans this much log time '
       '(0 = never)', 's', 0.0, 1e9),
    _p('record.cloud_rate', 0.0, 'rate at which ~/particles is recorded (bag, MCAP, .rrd); the '
       'live stream is not thinned (0 = every frame)', 'Hz', 0.0, 1000.0, runtime=True),
    _p('record.max_disk', 0, 'bytes of messages a bag directory may hold (0 = unlimited)',
       'bytes', 0, 2**62),
    _p('record.disk_policy', 'delete_oldest', 'past record.max_disk: delete the oldest splits '
       '(ring buffer) or stop recording', choices=('delete_oldest', 'stop')),
)

SPECS: dict[str, ParameterSpec] = {p.name: p for p in PARAMETERS}


class ParameterError(ValueError):
    """A parameter value refused, with the dotted name and the reason."""

    def __init__(self, name: str, reason: str):
        super().__init__(f'{name}: {reason}')
        self.name = name
        self.reason = reason


def defaults() -> dict[str, Any]:
    """The flat dict of every parameter's default, by dotted name."""
    return {p.name: copy.deepcopy(p.default) for p in PARAMETERS}


def flatten(tree: dict[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested dict -> {dotted name: value}; unknown names are kept (validate() refuses them)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(flatten(value, f'{name}.'))
        else:
            flat[name] = value
    return flat


def check_value(name: str, value: Any) -> Any:
    """Validate one parameter value; return it normalised (ints accepted for doubles)."""
    spec = SPECS.get(name)
    if spec is None:
        raise ParameterError(name, 'unknown parameter')
    default = spec.default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParameterError(name, f'expected true or false, got {value!r}')
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ParameterError(name, f'expected a string, got {value!r}')
        if spec.choices and value not in spec.choices:
            raise ParameterError(name, f'{value!r} is not one of {", ".join(spec.choices)}')
        return value
    if isinstance(default, list):
        if (not isinstance(value, (list, tuple)) or len(value) != len(default)
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise ParameterError(name, f'expected a list of {len(default)} numbers, got {value!r}')
        values = [float(v) for v in value]
        for v in values:
            _check_range(spec, v)
        return values
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, f'expected a number, got {value!r}')
    if isinstance(default, int):
        if isinstance(value, float):
            if not value.is_integer():
                raise ParameterError(name, f'expected an integer, got {value!r}')
            value = int(value)
        _check_range(spec, value)
        return value
    value = float(value)
    _check_range(spec, value)
    return value


def _check_range(spec: ParameterSpec, value: float) -> None:
    if not math.isfinite(value):
        raise ParameterError(spec.name, f'must be finite, got {value!r}')
    if spec.low is not None and value < spec.low:
        raise ParameterError(spec.name, f'{value!r} is below the minimum {spec.low!r}')
    if spec.high is not None and value > spec.high:
        raise ParameterError(spec.name, f'{value!r} is above the maximum {spec.high!r}')


def resolve(overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Defaults updated by `overrides` (flat or nested), each value validated, the contact
    names reconciled (`reconcile_contact`)."""
    params = defaults()
    for name, value in flatten(overrides or {}).items():
        params[name] = check_value(name, value)
    return reconcile_contact(params)


def reconcile_contact(params: dict[str, Any], changed: Collection[str] = ()) -> dict[str, Any]:
    """Make `walls.contact` and its older name `wall_contact` (center | surface) agree, in
    place, and return `params`. At start (nothing `changed`) surface wins if either name says
    it: both default to the centre, so a file or `--set` giving only one of them is obeyed. At
    run time the name in `changed` wins; both changed to different contacts is refused."""
    legacy = LEGACY_CONTACT[params['wall_contact']]
    if {'wall_contact', 'walls.contact'} <= set(changed) and legacy != params['walls.contact']:
        raise ParameterError('wall_contact', f'{params["wall_contact"]!r} contradicts '
                             f'walls.contact {params["walls.contact"]!r} set with it')
    if 'wall_contact' in changed or ('walls.contact' not in changed and legacy == 'surface'):
        params['walls.contact'] = legacy
    params['wall_contact'] = 'center' if params['walls.contact'] == 'centre' else 'surface'
    return params


@dataclass(frozen=True)
class Scenario:
    """A resolved physical case: the parameters and every derived quantity, SI units.

    Attributes beyond `params`: `kind` ('bv'|'srm'), `radius` a (m), `length` L (m),
    `velocity_scale` (U or U_w, m/s), `reynolds` (chamber Reynolds number, BV eq. 3.29 /
    SRM 1/eps), `kinematic_viscosity` nu (m^2/s) of the flow model, `viscosity` mu (Pa s),
    `gas_density` rho_f (kg/m^3) and `gas_density_source`.
    """

    params: dict[str, Any]

    def __getitem__(self, name: str) -> Any:
        return self.params[name]

    @property
    def kind(self) -> str:
        return self.params['chamber']

    @property
    def radius(self) -> float:
        return self.params['chamber_radius']

    @property
    def length_ratio(self) -> float:
        return self.params['length_ratio']

    @property
    def length(self) -> float:
        return self.radius * self.length_ratio

    @property
    def viscosity(self) -> float:
        return self.params['gas.viscosity']

    @property
    def velocity_scale(self) -> float:
        """U (BV) or U_w (SRM), m/s: the velocity unit of the nondimensional flow."""
        return self.params['bv.inlet_velocity' if self.kind == 'bv' else 'srm.wall_velocity']

    @property
    def reynolds(self) -> float:
        """Chamber Reynolds number: BV Re = V / (2 pi kappa) (eq. 3.29); SRM 1/eps."""
        if self.kind == 'bv':
            return self.params['bv.vortex_reynolds'] / (2.0 * math.pi * self.params['bv.kappa'])
        eps = self.params['srm.epsilon']
        return math.inf if eps == 0.0 else 1.0 / eps

    @property
    def kinematic_viscosity(self) -> float:
        """nu of the flow model, m^2/s: U a / Re (BV) or eps a U_w (SRM)."""
        return self.velocity_scale * self.radius / self.reynolds

    @property
    def gas_density_source(self) -> str:
        if self.params['gas.density'] > 0.0:
            return 'gas.density'
        return 'mu / nu, nu = U a / Re, Re = V/(2 pi kappa)' if self.kind == 'bv' \
            else 'mu / nu, nu = eps a U_w'

    @property
    def gas_density(self) -> float:
        """rho_f, kg/m^3: `gas.density` if > 0, else mu / nu of the flow model."""
        given = self.params['gas.density']
        if given > 0.0:
            return given
        nu = self.kinematic_viscosity
        if nu == 0.0:
            raise ParameterError('gas.density', 'cannot be derived for an inviscid flow '
                                 '(srm.epsilon = 0): set it explicitly')
        return self.viscosity / nu

    def particle_density(self, density_ratio: float) -> float:
        """rho_p = delta rho_f, kg/m^3."""
        return density_ratio * self.gas_density

    def response_time(self, diameter: float, density: float) -> float:
        """Stokes response time tau_p = rho_p D^2 / (18 mu), s."""
        return density * diameter**2 / (18.0 * self.viscosity)

    def flow_time(self) -> float:
        """a / U (BV) or a / U_w (SRM), s (inf in still gas)."""
        return self.radius / self.velocity_scale if self.velocity_scale > 0 else math.inf

    def derived(self) -> dict[str, float]:
        """The derived quantities a user sees in the README table and run reports."""
        d = self.params['particle.diameter']
        rho_p = self.particle_density(self.params['particle.density_ratio'])
        tau = self.response_time(d, rho_p)
        return {
            'reynolds': self.reynolds,
            'kinematic_viscosity': self.kinematic_viscosity,
            'gas_density': self.gas_density,
            'particle_density': rho_p,
            'response_time': tau,
            'flow_time': self.flow_time(),
            'stokes_number': tau / self.flow_time() if self.velocity_scale > 0 else 0.0,
        }


def scenario(overrides: dict[str, Any] | None = None) -> Scenario:
    """Validate `overrides` over the defaults and build the Scenario (checks rho_f too)."""
    sc = Scenario(resolve(overrides))
    _ = sc.gas_density  # raises ParameterError when it cannot be derived
    return sc
