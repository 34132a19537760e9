"""What each fabrication mode asks of the stages, decided in one place.

A job's ``mode`` picks the constraints of the segmentation (Sec. 3: C1 and C2
for height fields, Eq. 4's shell constraint for molds, Sec. 8.5's overhang
limit for printing), whether the segments are deformed (Sec. 6) and which
solids are built (Sec. 8.1 mold pieces, 8.2 milled parts, 8.5 printed
parts). Every stage reads these fields instead of testing the mode again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pipeline.params import Mode
from segment.energy import SegmentKind, ShellConstraint

#: Default mold wall beyond the cast, as a fraction of the bbox diagonal.
MOLD_WALL_FRACTION = 0.1
#: Milled part's base below its lowest point, as a fraction of the bbox diagonal.
MILL_BASE_FRACTION = 0.05


@dataclass(frozen=True)
class Fabrication:
    """The stages' view of a mode.

    Attributes
    ----------
    mode : {"mold", "mill", "print"}
    segment_kind : {"height_field", "overhang"}
        Face sets and energy: height fields (C1 + C2) or overhang-limited
        segments (Sec. 8.5, C2 does not apply).
    shell : {"wall", "eq4", "none"}
        The shell constraint between segments: "wall" for mold pieces that
        are pulled apart (some contact wall lets both slide off; Eq. 4 is its
        case of walls along the normal), none for glued milled parts and
        printed parts.
    deform : bool
        Segments are deformed into height fields (Sec. 6); print mode
        prints the input as it is.
    pieces : {"mold", "mill", "print"}
        Solids built: mold pieces behind the surface along +d, milled parts
        along -d down to a base, or printed parts closed by planar bases.
    tool_side : {1, -1}
        Sign of the tool axis relative to the segment direction d: a mold
        piece's cavity side is milled from -d, a milled part from +d.
    removal : bool
        Pieces are pulled off the cast and each other (removability applies).
    """

    mode: Mode
    segment_kind: SegmentKind
    shell: ShellConstraint
    deform: bool
    pieces: Literal["mold", "mill", "print"]
    tool_side: Literal[1, -1]
    removal: bool

    def extent(self, wall_thickness: float | None, diag: float) -> float:
        """The piece's extent beyond the surface along its axis, input units.

        Parameters
        ----------
        wall_thickness : float or None
            The user's mold wall (input units); None for the default.
        diag : float
            Bounding-box diagonal of the surface, input units.
        """
        if self.pieces == "mold":
            return wall_thickness if wall_thickness is not None else MOLD_WALL_FRACTION * diag
        if self.pieces == "mill":
            return MILL_BASE_FRACTION * diag
        return 0.0


_MODES: dict[str, Fabrication] = {
    "mold": Fabrication("mold", "height_field", "wall", True, "mold", -1, True),
    "mill": Fabrication("mill", "height_field", "none", True, "mill", 1, False),
    "print": Fabrication("print", "overhang", "none", False, "print", 1, False),
}


def fabrication(mode: Mode) -> Fabrication:
    """The :class:`Fabrication` of ``mode``.

    Raises
    ------
    ValueError
        An unknown mode.
    """
    try:
        return _MODES[mode]
    except KeyError:
        raise ValueError(f"mode must be one of {sorted(_MODES)}, got {mode!r}") from None
