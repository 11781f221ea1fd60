"""The library of candidate physical effects the nominal model may lack.

Each candidate is a parametric term with a physical meaning and an equation; it is switched on by
freeing model parameters that are zero (or nominal) in the nominal vehicle, or, for the actuator
lags, by adding the lag's states to the model (``params.rotor_lag`` / ``params.servo_lag``).

For ranking, every candidate is linearized at its null value. The lags are singular there (the
state dimension changes), so their null direction is the small-lag limit: a first-order lag with
time constant tau delays its input by tau, ``omega_act ~ omega_cmd - tau d(omega_cmd)/dt``.
A candidate may also carry a *shape* parameter that its null value leaves undefined (the reach of
the near-surface loss: at zero loss every reach gives the same model). Its ranking then profiles the
shape over a grid (each grid value gives a one-parameter linearization; the best is kept, the score
test's p-value is multiplied by the effective number of independent tests among them, and the BIC counts the shape as a
parameter), and the refit frees it, starting from the best grid value. A candidate may further be
refitted as a *table* (the surface loss: its depth profile as node values), started on the best
parametric profile; the parametric form then only ranks it.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from tjff_ocp.model.propulsion import SURFACE_TABLE_DEPTHS, SURFACE_TABLE_PARAMS, surface_loss_fraction
from tjff_ocp.params import VehicleParams

__all__ = ["Candidate", "LIBRARY", "candidate", "augment_params", "REPLACES", "RIVALS", "SIMPLER", "simpler_form",
           "JOINT_FREES", "joint_frees"]


@dataclass(frozen=True)
class Candidate:
    """One physical effect.

    Attributes
    ----------
    name : identifier (``current``, ``rotor_lag``, ...)
    title : what it is physically
    equation : the term it adds to the model
    params : model parameters it frees (names of ``model.param_names``)
    structural : ``rotor`` or ``servo`` if the effect adds lag states, else ``""``
    start : initial value of each parameter for the nonlinear refit (lags start at 0.05 s)
    shape : ``(parameter, grid)``: a parameter of ``params`` undefined at the null value of the
        others, profiled over ``grid`` for the ranking and freed in the refit (see the module text)
    table, table_depths, table_relevance : if set, the refit fits the effect as a table of these
        model parameters (node values at ``table_depths``) instead of ``params``, started on the
        best profile of ``params`` (:meth:`table_start`); each node's relevance scale
    judged : the parameters whose size and significance decide whether the effect is there (default:
        all of ``params``); the servo's rate limit is judged by its inverse rate limit alone, since its
        time constant is the servo lag's
    relevance : smallest physically relevant deviation of each parameter from its null value [SI]
        (a current of 1 cm/s, a CG shift of 0.5 mm, 5 mL of displaced volume, ...). A refit whose
        estimates all lie below it is *negligible*: it may lower the held-out error by absorbing
        what another, misspecified term leaves, but it names no physical effect, so it is not
        accepted (reported in ``refused``).
    """

    name: str
    title: str
    equation: str
    params: tuple[str, ...]
    structural: str = ""
    start: tuple[float, ...] = ()
    relevance: tuple[float, ...] = ()
    shape: tuple[str, tuple[float, ...]] | tuple[()] = ()
    table: tuple[str, ...] = ()
    table_depths: tuple[float, ...] = ()
    table_relevance: float = 0.0
    judged: tuple[str, ...] = ()

    def table_start(self, values: dict[str, float]) -> dict[str, float]:
        """Node values of the table that reproduce this candidate's profile with ``values``
        (``{c_surface, L_surface}``) at the table depths."""
        c, L = values[self.params[0]], values[self.shape_param]
        return {n: float(ca.DM(surface_loss_fraction(ca.DM(z), c, L))) for n, z in zip(self.table, self.table_depths)}

    @property
    def shape_param(self) -> str:
        """The shape parameter's name ("" if none)."""
        return self.shape[0] if self.shape else ""

    def relevance_of(self, param: str) -> float:
        """The relevance scale of one of this candidate's parameters (0 if none is set)."""
        if param in self.table:
            return self.table_relevance
        if not self.relevance:
            return 0.0
        return float(self.relevance[self.params.index(param)])


LIBRARY: tuple[Candidate, ...] = (
    Candidate("current", "constant 3-D water current", "nu_r = nu - [R_nb^T v_c_n; 0], v_c_n = (vc_n, vc_e, vc_d)",
              ("vc_n", "vc_e", "vc_d"), relevance=(0.01, 0.01, 0.01)),
    Candidate("rotor_lag", "first-order thruster (rotor-speed) lag", "d omega/dt = (omega_cmd - omega) / tau_rotor",
              ("tau_rotor",), "rotor", (0.05,), (0.01,)),
    Candidate("servo_lag", "first-order tilt-servo lag", "d beta/dt = (beta_cmd - beta) / tau_servo",
              ("tau_servo",), "servo", (0.05,), (0.01,)),
    # a real servo's speed is limited: on steps and doublets the first-order lag leaves a residual. The rate
    # limit enters by its inverse k = 1 / r_max (0: no limit; model.vehicle.servo_rate): a refit whose k is not
    # significant, or below 0.05 s/rad (a limit above 20 rad/s), names no rate limit. It is ranked by the servo
    # lag's small-lag direction and refitted from a 3.3 rad/s limit (at k = 0 its sensitivity is zero)
    Candidate("servo_rate_limit", "rate-limited tilt servo (first-order lag with a rate limit)",
              "d beta/dt = v / (1 + (k_servo v)^16)^(1/16), v = (beta_cmd - beta) / tau_servo, rate limit 1 / k_servo",
              ("tau_servo", "k_servo"), "servo", (0.05, 0.3), (0.01, 0.05), judged=("k_servo",)),
    Candidate("cg_offset", "horizontal CG offset", "r_G = (x_G, y_G, z_G) in M_RB, C_RB and g(eta)", ("x_G", "y_G"),
              relevance=(5e-4, 5e-4)),
    Candidate("buoyancy", "weight/buoyancy mismatch (displaced volume)", "B = rho g V", ("V",), relevance=(5e-6,)),
    Candidate("payload", "weight/buoyancy mismatch (mass: payload, water in the hull)", "W = m g, m in M_RB", ("m",), relevance=(0.005,)),
    Candidate("coupled_damping", "cross-coupled linear damping", "D(2,4) = D(4,2) = dC_sway_roll, D(1,5) = D(5,1) = dC_surge_pitch",
              ("dC_sway_roll", "dC_surge_pitch"), relevance=(0.01, 0.01)),
    Candidate("inflow_loss", "thrust loss with axial inflow (advance ratio, open-water curve to second order in J)",
              "T_i -= c_inflow omega_i V_a,i + c_inflow2 V_a,i^2", ("c_inflow", "c_inflow2"),
              relevance=(0.005, 0.1)),
    # the profile of Minsaas et al. (1983) with free magnitude and reach (model.propulsion.surface_loss_fraction);
    # the reach is profiled on a geometric grid from 0.67 to 5 propeller radii
    Candidate("surface_loss", "thrust loss near the surface (ventilation, loss of disc area)",
              "ranked as T_i *= 1 - c_surface (1 - d_i / L_surface)_+^1.258, refitted as T_i *= 1 - sum_k cs_k "
              "hat_k(d_i) (nodes at 0, 0.1, ..., 0.4 m, zero from 0.5 m)", ("c_surface", "L_surface"),
              relevance=(0.02, float("inf")), shape=("L_surface", (0.08, 0.12, 0.18, 0.27, 0.40, 0.60)),
              table=SURFACE_TABLE_PARAMS, table_depths=SURFACE_TABLE_DEPTHS[:-1], table_relevance=0.02),
    Candidate("cg_height", "CG height (metacentric height via the CG)", "r_G = (0, 0, z_G): restoring moment W z_G", ("z_G",),
              relevance=(5e-4,)),
    Candidate("cb_height", "CB height (metacentric height via the CB)", "r_B = (0, 0, z_B): restoring moment -B z_B", ("z_B",),
              relevance=(5e-4,)),
    # faults of real vehicles: a damaged, fouled or mis-mounted propeller, and an ESC calibration offset. The
    # efficiencies' common factor is the thrust coefficient: with this candidate Kt_water and Kq_water are not
    # refitted (pipeline._refit), so the four efficiencies carry it
    Candidate("rotor_efficiency", "per-rotor thrust/torque efficiency (damaged, fouled or mis-mounted propeller)",
              "T_i, Q_i *= eta_i", ("eta_1", "eta_2", "eta_3", "eta_4"), relevance=(0.05, 0.05, 0.05, 0.05)),
    Candidate("rotor_offset", "per-rotor command offset (ESC calibration)", "omega_cmd,i += domega_i",
              ("domega_1", "domega_2", "domega_3", "domega_4"), relevance=(3.0, 3.0, 3.0, 3.0)),
)

#: Base parameters a candidate replaces while it is in the model (they are not refitted with it).
REPLACES: dict[str, tuple[str, ...]] = {"rotor_efficiency": ("Kt_water", "Kq_water")}

#: Base parameters refitted with a set of candidates that holds all of the key's (and only then): a payload hung
#: below the CG (``payload`` + ``cg_height``: more mass, a lower CG) also adds m0 m_p dz^2 / (m0 + m_p) to the roll
#: and pitch inertia about the combined CG, about 1 % of the nominal inertia for 0.15 kg 3 cm below it. Without it
#: the refit moves the CG height and the mass to mimic the inertia, by 5-15 standard errors (benchmarks/
#: bench_coverage.py: the 95 % intervals of z_G covered the truth in 2 of 10 records, with it free in 10 of 10).
JOINT_FREES: dict[frozenset[str], tuple[str, ...]] = {frozenset({"payload", "cg_height"}): ("I_xx", "I_yy")}

#: Candidates that explain the same static imbalance by different physics. A buoyancy error (a volume: rho g dV,
#: no mass) and a payload (a mass: its weight *and* its inertia, m in M_RB) give the same B - W; only the
#: acceleration response to thrust and to the hydrodynamic forces tells them apart. Whenever one of them is
#: refitted as a screened set its rival is refitted too, so that the held-out data decide the name, or the pair
#: is reported as not distinguishable on the record (pipeline, "collinear pair").
RIVALS: dict[str, tuple[str, ...]] = {"payload": ("buoyancy",), "buoyancy": ("payload",)}

#: A candidate -> the simpler candidate nested in it (the extra parameters at their null value give the simpler
#: one exactly): a servo whose rate limit is never reached is a first-order servo lag. When both refits explain
#: the held-out data about equally (held-out cost within ``min_gain``, or the training cost not lower by the
#: BIC's log(n) per extra parameter), the simpler one is named (``pipeline._prefer_simpler``).
SIMPLER: dict[str, str] = {"servo_rate_limit": "servo_lag"}


def joint_frees(names) -> tuple[str, ...]:
    """The base parameters :data:`JOINT_FREES` adds to a refit of the candidates ``names``."""
    have = set(names)
    return tuple(dict.fromkeys(n for key, extra in JOINT_FREES.items() if key <= have for n in extra))


def simpler_form(name: str) -> str:
    """The simpler candidate nested in ``name`` ("" if none, see :data:`SIMPLER`)."""
    return SIMPLER.get(name, "")


def candidate(name: str) -> Candidate:
    """A library candidate by name."""
    for c in LIBRARY:
        if c.name == name:
            return c
    raise KeyError(f"unknown candidate '{name}'; library: {', '.join(c.name for c in LIBRARY)}")


def augment_params(params: VehicleParams, names: tuple[str, ...] | list[str]) -> VehicleParams:
    """Vehicle parameters with the structure of the given candidates (lag states switched on)."""
    out = params
    for n in names:
        c = candidate(n)
        if c.structural == "rotor" and out.rotor_lag is None:
            out = out.replace(rotor_lag=c.start[0])
        if c.structural == "servo" and out.servo_lag is None:
            out = out.replace(servo_lag=c.start[0])
        if "k_servo" in c.params and out.servo_rate_limit is None:
            out = out.replace(servo_rate_limit=1.0 / c.start[c.params.index("k_servo")])
    return out
