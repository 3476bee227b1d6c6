"""Settings and records of a belt run: options, contact events, the run's outcome."""
from __future__ import annotations

from dataclasses import dataclass, field

#: Pattern names shared with the geometrical model (its classifier is reused on the orbit): the
#: seed's four, straight, steady coiling (V = 0), and the asymmetric loops and meanders of the
#: branches born at symmetry breaking; anything else (a resonant orbit) is "other".
BELT_PATTERNS = ("translated_coiling", "alternating_loops", "W_pattern", "meanders", "straight", "steady_coiling",
                 "asymmetric_alternating_loops", "asymmetric_meanders")

#: Contact events (see :mod:`solver.rod.scenes.belt.contact`): a point of the hanging thread
#: ahead of the contact reached the belt (``touchdown``: the arch behind it is laid and the
#: new contact starts stuck; ``roll``: the touch is inside the last cell, unresolved by the
#: mesh, and the new contact lays at once), the laying speed fell to zero (``stick``), the
#: vertical curvature of a stuck contact relaxed to zero (``unstick``).
EVENT_KINDS = ("touchdown", "roll", "stick", "unstick")

#: How a run ended: with a measured pattern, at its time limit without one, or failed.
STATUSES = ("ok", "not_periodic", "failed")


@dataclass
class BeltOptions:
    """Numerical settings of a belt run.

    Attributes:
        tol: relative local-error tolerance of the BDF steps; the absolute one is ``tol``
            times each differential unknown's scale (R_c for lengths, 1 for the tangent).
        order: BDF order.
        return_tol: Poincare return distance that counts as periodic (x in R_c, theta in rad).
        measure_periods: periods recorded once the orbit is periodic (at least 3 for its
            signature).
        max_crossings: the longest period looked for, in section crossings.
        straight_tol: lateral range of the contact over a coiling period (in R_c) below which
            the thread has settled onto the straight pattern (along the belt: 100 straight_tol).
        event_tol: relative time tolerance of event location (of the step).
        roll_cells: the roll zone, this many of the last cells of the mesh at the contact
            (below the mesh's resolution there): a touch inside it, or a heel lying within
            ``heel_tol`` of the belt over it, lays the whole zone at once.
        heel_tol: the height (in R_c) of the thread at the upstream end of the roll zone,
            above the contact, below which the heel counts as lying flat on the belt.
        roll_speed: the laying speed (in U_c) above which the heel counts as rolling onto the
            belt (the glued contact's laying speed diverges as the third derivative of the
            height there goes to zero): the roll zone is laid at once.
        penetration_tol: how far below the belt (in R_c) any point of the thread may be
            before the state counts as unphysical (an event missed: the step is rejected).
        tangent_tol: the largest | |d| - 1 | accepted (the discretisation keeps it at its
            error level, about 1e-3 at 40 P3 cells where the thread bends most; more is an
            unphysical state).
        max_step: the longest time step, in coiling periods (the error estimate sees only the
            shape: a nearly steady thread would otherwise step over a touchdown or a whole
            period; a growth rate measured on a motion far below the tolerance is the BDF
            image of the true one at this step, 9 % off at 0.1 and tol 1e-5, see
            tests/test_belt_onset.py).
        snapshots_per_period: hanging-thread snapshots per coiling period (thread.xdmf).
        max_steps: cap on the number of steps.
        max_retries: consecutive failed or rejected steps before the run stops as failed.
        detect: stop once the pattern is measured (a belt); without, the run goes to its time
            limit and the records are analysed afterwards (a tool path: the substrate's
            velocity changes, the belt's Poincare section does not apply).
    """

    # -- the time steps
    tol: float = 1e-5
    order: int = 3
    max_step: float = 0.1
    # -- the pattern detector
    return_tol: float = 1e-3
    measure_periods: int = 3
    max_crossings: int = 12
    straight_tol: float = 1e-4
    detect: bool = True
    # -- the contact's events and the checks of the state
    event_tol: float = 1e-10
    roll_cells: float = 1.0
    heel_tol: float = 1e-5
    roll_speed: float = 5.0
    penetration_tol: float = 1e-3
    tangent_tol: float = 1e-2
    # -- the recording and the limits of a run
    snapshots_per_period: int = 20
    max_steps: int = 10**7
    max_retries: int = 6


@dataclass
class BeltEvent:
    """A contact event: where, and what it laid at once.

    Attributes:
        kind: one of :data:`EVENT_KINDS`.
        t: time of the event.
        s: hanging length after the event.
        L_before: hanging length before it.
        laid_length: arc length laid at once (the arch of a touchdown, the piece of a roll).
        laid_volume: the volume of that piece.
        hanging_volume_change: the volume the hanging thread lost (the belt receives it).
        press: the largest height change of a press (roll only), in the thread's units.
    """

    kind: str
    t: float
    s: float
    L_before: float
    # -- what it laid at once
    laid_length: float = 0.0
    laid_volume: float = 0.0
    hanging_volume_change: float = 0.0
    press: float = 0.0

    def row(self) -> list[float]:
        """The numbers of the event (kind as its index in :data:`EVENT_KINDS`)."""
        return [EVENT_KINDS.index(self.kind), self.t, self.s, self.L_before, self.laid_length, self.laid_volume,
                self.hanging_volume_change, self.press]

    @classmethod
    def from_row(cls, row) -> BeltEvent:
        """The inverse of :meth:`row`."""
        return cls(EVENT_KINDS[int(row[0])], *(float(v) for v in row[1:]))


@dataclass
class BeltRun:
    """The outcome of a belt run (see :meth:`BeltSimulation.run`).

    ``status`` is ``ok`` (a pattern, or straight), ``not_periodic`` (the time limit reached
    without a periodic orbit) or ``failed`` (the run could not go on; ``reason`` says why,
    the records up to the last accepted step are kept).
    """

    pattern: str
    status: str
    periodic: bool
    reason: str
    period: float
    return_distance: float
    signature: dict
    t: float
    steps: int
    rejected_steps: int
    events: dict
    mass_balance: float
    power_balance: float
    max_penetration: float
    wall_time_s: float
    stats: dict
    measure_from: float
    retries: int = 0
    checks: dict = field(default_factory=dict)

    @property
    def touchdowns(self) -> int:
        """Touchdowns ahead of the contact."""
        return int(self.events.get("touchdown", 0))

    @property
    def rolls(self) -> int:
        """Touches inside the last cell (laid and pressed)."""
        return int(self.events.get("roll", 0))

    @property
    def sticks(self) -> int:
        """Times the contact stopped laying."""
        return int(self.events.get("stick", 0))
