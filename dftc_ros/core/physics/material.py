"""Isotropic linear-elastic material with strain-rate damping (O'Brien & Hodgins 1999).

The elastic part is described by Young's modulus E (Pa) and Poisson's ratio nu; the FEM uses
the Lame parameters lambda and mu derived from them. The viscous part uses the two O'Brien &
Hodgins coefficients phi and psi (Pa*s), which play the role of lambda and mu for the strain
rate: phi damps volume change, psi damps shear.
"""

from dataclasses import dataclass
import math
from typing import Mapping, Tuple

from dftc_ros.core.errors import SceneError


def lame_parameters(youngs_modulus: float, poisson_ratio: float) -> Tuple[float, float]:
    """Return the Lame parameters (lambda, mu) in Pa of an isotropic material.

    youngs_modulus: E in Pa; poisson_ratio: nu, dimensionless, in [0, 0.5).
    lambda = E nu / ((1 + nu)(1 - 2 nu)), mu = E / (2 (1 + nu)).
    """
    lam = youngs_modulus * poisson_ratio / ((1.0 + poisson_ratio) * (1.0 - 2.0 * poisson_ratio))
    mu = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
    return lam, mu


def _check(source: str, field: str, value, ok: bool, expected: str) -> None:
    if not ok:
        raise SceneError(source, field, 'out of range', value, expected)


@dataclass(frozen=True)
class Material:
    """Material of a deformable body, SI units.

    youngs_modulus: E, Pa, finite and > 0.
    poisson_ratio: nu, dimensionless, 0 <= nu < 0.5.
    density: rho, kg/m^3, finite and > 0.
    damping_phi: phi, Pa*s, >= 0 -- viscosity of volume change (O'Brien & Hodgins).
    damping_psi: psi, Pa*s, >= 0 -- viscosity of shear (O'Brien & Hodgins).
    source: name used in error messages (a scene file path and field, or a label).
    """

    youngs_modulus: float
    poisson_ratio: float
    density: float
    damping_phi: float = 0.0
    damping_psi: float = 0.0
    source: str = 'material'

    def __post_init__(self):
        for field in ('youngs_modulus', 'poisson_ratio', 'density', 'damping_phi',
                      'damping_psi'):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise SceneError(self.source, field, 'not a number', value,
                                     'a finite real number') from None
            object.__setattr__(self, field, float(value))
        e, nu = self.youngs_modulus, self.poisson_ratio
        _check(self.source, 'youngs_modulus', e, math.isfinite(e) and e > 0.0,
               'finite and > 0 Pa')
        _check(self.source, 'poisson_ratio', nu, math.isfinite(nu) and 0.0 <= nu < 0.5,
               '0 <= nu < 0.5')
        _check(self.source, 'density', self.density,
               math.isfinite(self.density) and self.density > 0.0, 'finite and > 0 kg/m^3')
        for field in ('damping_phi', 'damping_psi'):
            value = getattr(self, field)
            _check(self.source, field, value, math.isfinite(value) and value >= 0.0,
                   'finite and >= 0 Pa*s')
        lam, mu = lame_parameters(e, nu)
        if not (math.isfinite(lam) and math.isfinite(mu)):
            raise SceneError(self.source, 'poisson_ratio', 'gives a non-finite Lame parameter',
                             nu, 'nu further from 0.5')

    @property
    def lame_lambda(self) -> float:
        """First Lame parameter lambda, Pa."""
        return lame_parameters(self.youngs_modulus, self.poisson_ratio)[0]

    @property
    def lame_mu(self) -> float:
        """Shear modulus mu (second Lame parameter), Pa."""
        return lame_parameters(self.youngs_modulus, self.poisson_ratio)[1]

    @property
    def bulk_modulus(self) -> float:
        """Bulk modulus K = lambda + 2 mu / 3, Pa."""
        lam, mu = lame_parameters(self.youngs_modulus, self.poisson_ratio)
        return lam + 2.0 * mu / 3.0

    @property
    def p_wave_modulus(self) -> float:
        """P-wave (constrained) modulus lambda + 2 mu, Pa."""
        lam, mu = lame_parameters(self.youngs_modulus, self.poisson_ratio)
        return lam + 2.0 * mu

    @property
    def wave_speed(self) -> float:
        """Dilatational (P) wave speed sqrt((lambda + 2 mu) / rho), m/s."""
        return math.sqrt(self.p_wave_modulus / self.density)

    @property
    def shear_wave_speed(self) -> float:
        """Shear (S) wave speed sqrt(mu / rho), m/s."""
        return math.sqrt(self.lame_mu / self.density)

    @classmethod
    def from_mapping(cls, values: Mapping, source: str = 'material') -> 'Material':
        """Build from a mapping with the field names above (as a scene file gives them).

        Unknown keys and missing required keys raise SceneError naming ``source`` and the key.
        """
        allowed = ('youngs_modulus', 'poisson_ratio', 'density', 'damping_phi', 'damping_psi')
        unknown = sorted(set(values) - set(allowed))
        if unknown:
            raise SceneError(source, unknown[0], 'unknown material field', None,
                             'one of ' + ', '.join(allowed))
        for required in allowed[:3]:
            if required not in values:
                raise SceneError(source, required, 'missing', None, 'a number')
        return cls(source=source, **{k: values[k] for k in allowed if k in values})
