"""Job parameters to stage options, in one place.

Every option a stage takes from a job is mapped here, so that the CLI, the
service and the benchmarks run the same stages with the same settings.
"""

from __future__ import annotations

from dataclasses import dataclass

from deform.arap import ArapOptions
from mold.pieces import PieceBack
from pipeline.fabrication import Fabrication, fabrication
from pipeline.params import JobParams
from segment.directions import DirectionOptions
from segment.energy import EnergyOptions
from segment.expansion import ExpansionOptions
from segment.facesets import FaceSetOptions
from segment.visibility import AccessMode


@dataclass(frozen=True)
class ChannelSizes:
    """Sprue and vents of a mold (mm, whatever the input's unit).

    Attributes
    ----------
    sprue_diameter, funnel_diameter, vent_diameter : float
        mm.
    vent_persistence : float
        mm: maxima of the cast that persist less get no vent.
    pour_direction : (3,) tuple of float or None
        Fixed up direction while pouring; None: chosen.
    """

    sprue_diameter: float = 6.0
    funnel_diameter: float = 15.0
    vent_diameter: float = 1.5
    vent_persistence: float = 1.0
    pour_direction: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class FastenerSizes:
    """Flanges and keys of a mold (mm, whatever the input's unit).

    Attributes
    ----------
    flanges : bool
        Build flanges with bolt holes; False: keys only.
    keys : bool
    key_diameter, key_clearance, bolt_diameter : float
        mm.
    """

    flanges: bool = True
    keys: bool = True
    key_diameter: float = 4.0
    key_clearance: float = 0.2
    bolt_diameter: float = 3.4


@dataclass(frozen=True)
class StageOptions:
    """The options of every stage of one job.

    Attributes
    ----------
    fabrication : Fabrication
        What the mode asks of the stages.
    facesets : FaceSetOptions
    energy : EnergyOptions
    expansion : ExpansionOptions
    arap : ArapOptions
    accessibility : {"off", "exclude"}
        Mold mode: whether face-set memberships blocked along their direction
        are taken out before the labeling (:mod:`segment.visibility`).
    piece_back : {"plane", "shell", "mixed"}
        Mold pieces' back (:class:`mold.assembly.AssemblyOptions`).
    channels : ChannelSizes or None
        Mold mode: the sprue and vents to cut; None: none.
    fasteners : FastenerSizes or None
        Mold mode: flanges and keys; None: neither.
    cavity_scale : float
        Mold mode: the pieces are built around the cast scaled by this about
        its bounding-box centre (1 + shrinkage); 1 otherwise.
    """

    fabrication: Fabrication
    facesets: FaceSetOptions
    energy: EnergyOptions
    expansion: ExpansionOptions
    arap: ArapOptions
    accessibility: AccessMode = "off"
    piece_back: PieceBack = "mixed"
    channels: ChannelSizes | None = None
    fasteners: FastenerSizes | None = None
    cavity_scale: float = 1.0


def stage_options(params: JobParams, workers: int = 2) -> StageOptions:
    """The stage options of a job run with ``workers`` CPU workers (a setting of the machine, not of the job)."""
    fab = fabrication(params.mode)
    return StageOptions(
        fabrication=fab,
        facesets=FaceSetOptions(
            gamma=params.gamma,
            min_set_area=params.min_set_area,
            sampling=DirectionOptions(budget=params.direction_budget, adaptive_fraction=params.adaptive_fraction),
            workers=workers,
            kind=fab.segment_kind,
            overhang_angle=params.overhang_angle,
        ),
        energy=EnergyOptions(label_cost=params.label_cost, kind=fab.segment_kind, shell=fab.shell),
        expansion=ExpansionOptions(restarts=params.restarts, max_sweeps=params.max_sweeps, workers=workers,
                                   seed=params.seed),
        arap=ArapOptions(max_iter=params.arap_iterations, tol=params.arap_tol),
        accessibility=params.accessibility if fab.removal else "off",
        piece_back=params.piece_back,
        channels=ChannelSizes(params.sprue_diameter, params.funnel_diameter, params.vent_diameter,
                              params.vent_persistence, params.pour_direction)
        if params.channels and fab.pieces == "mold" else None,
        fasteners=FastenerSizes(params.flanges, params.keys, params.key_diameter, params.key_clearance,
                                params.bolt_diameter)
        if (params.flanges or params.keys) and fab.pieces == "mold" else None,
        cavity_scale=1.0 + params.shrinkage / 100.0 if fab.pieces == "mold" else 1.0,
    )
