"""Job parameters: one pydantic model shared by the CLI and the HTTP API.

Lengths and areas marked "unit cube" are in the scale where the mesh fits in
[0, 1]^3, as in the paper (Sec. 8.1); lengths marked "input units" are in the
units of the uploaded file.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AliasChoices, BaseModel, ConfigDict, Field, model_validator

Mode = Literal["mold", "mill", "print"]
Unit = Literal["mm", "cm", "m", "in"]
#: Lengths a job may give, at most this many bbox diagonals of its mesh.
MAX_LENGTH_DIAGONALS = 100.0
#: Metres per input unit.
UNIT_TO_M: dict[str, float] = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "in": 0.0254}


class Stroke(BaseModel):
    """A brush stroke selecting faces (Sec. 5.3)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    points: list[tuple[float, float, float]] = Field(
        min_length=1, max_length=100_000, description="Stroke samples (x, y, z), input units."
    )
    radius: float = Field(gt=0.0, le=1e12, description="Brush radius, input units.")
    metric: Literal["euclidean", "geodesic"] = Field(
        "euclidean", description="Face centroids within radius of the stroke in space, or along the surface."
    )


class Region(BaseModel):
    """Faces of a constraint region: explicit indices of mesh.ply and/or brush strokes."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    name: str | None = Field(None, max_length=200, description="Named in error messages.")
    faces: list[Annotated[int, Field(ge=0)]] = Field(
        default_factory=list, max_length=20_000_000, description="Face indices into mesh.ply (the cleaned mesh)."
    )
    strokes: list[Stroke] = Field(default_factory=list, max_length=10_000)


#: Keys of jobs recorded when these were job parameters (now the operator's settings); dropped on reading.
LEGACY_PARAMS = ("workers", "max_triangles")


def stored_params(raw: dict) -> dict:
    """Job parameters as stored, without :data:`LEGACY_PARAMS`."""
    return {k: v for k, v in raw.items() if k not in LEGACY_PARAMS}


class JobParams(BaseModel):
    """Parameters of a heightcut run."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, allow_inf_nan=False)

    mode: Mode = Field(
        "mold",
        description="mold: C1, C2 and the shell constraint, mold pieces; "
        "mill: C1 and C2 only, height-field parts with flat backs; "
        "print: limited overhang (Sec. 8.5, Eq. 17-18), printable parts with planar bases.",
    )
    overhang_angle: float = Field(
        45.0,
        ge=1.0,
        le=89.0,
        description="print mode: largest overhang printed without support, degrees from the horizontal.",
    )
    direction_budget: int = Field(
        600,
        ge=6,
        le=5000,
        validation_alias=AliasChoices("direction_budget", "directions"),
        description="Directions sampled on the Gauss sphere (Sec. 4.3); also accepted as `directions`.",
    )
    adaptive_fraction: float = Field(0.3, ge=0.0, le=0.9, description="Share of the budget spent near area maxima.")
    gamma: float = Field(
        0.05, ge=0.0, le=1.0, description="Relaxation threshold, projected area, unit cube (Sec. 4.1)."
    )
    label_cost: float = Field(1000.0, ge=0.0, le=1e9, description="Cost lambda per label used, unit cube (Sec. 5.1).")
    restarts: int = Field(4, ge=1, le=64, description="Alpha-expansion restarts with random label orders (Sec. 5.2).")
    max_sweeps: int = Field(8, ge=1, le=100, description="Expansion sweeps per restart at most.")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="Seed of every random choice.")
    min_set_area: float = Field(
        1e-3, ge=0.0, le=1.0, description="Drop face sets smaller than this when covered elsewhere (unit cube area)."
    )
    arap_iterations: int = Field(30, ge=0, le=500, description="ARAP iteration cap (Sec. 6.4).")
    arap_tol: float = Field(1e-5, gt=0.0, le=1.0, description="ARAP stop on relative energy change.")
    wall_thickness: float | None = Field(
        None, gt=0.0, description="Mold wall beyond the cast, input units (default 10% of the bbox diagonal)."
    )
    repair_rounds: int = Field(
        2, ge=0, le=10, description="While the deformation leaves faces farther from the input than max_deviation, "
        "those faces and the flipped islands of segments still no height field are taken out of their face sets "
        "and the labeling re-optimised, at most this many times (default 2; meshes up to 100,000 faces; 0: off).")
    removal_rounds: int = Field(
        2, ge=0, le=5, description="Mold mode: while pieces are blocked by the cast or segments are no height field "
        "after deformation, the faces of the blocked pieces leave every direction's face set along which their ray "
        "hits the surface, the folded segments' flipped islands leave the sets where they are flipped, and the "
        "labeling is re-optimised, deformed and built again: at most this many times, and only while each round "
        "is better (fewer stuck, overlapping, folded or shell-violating pieces); the best result is kept. The first "
        "round re-optimises the whole labeling, later ones only near the pieces still to fix. "
        "Meshes over 100,000 faces run no round (memory).")
    target_size: float | None = Field(
        None, gt=0.0, le=1e7, allow_inf_nan=False,
        description="Scale the input about the origin so that its longest bounding-box side is this long "
        "(in `unit`) before anything else; mesh.ply and every output are then in that scale, and stroke points "
        "refer to it. Default: the input's own size.",
    )
    max_deviation: float | None = Field(
        None, gt=0.0, allow_inf_nan=False,
        description="Largest distance admitted between the input and the cast, both ways, input units "
        "(default 1% of the bbox diagonal; at most the diagonal). A result beyond it is not manufacturable.",
    )
    contact_width: float | None = Field(
        None,
        gt=0.0,
        description="Width of the contact walls between neighbouring mold pieces, along the surface "
        "normal at the seam, input units (default a fifth of the wall thickness; narrower where a seam bends).",
    )
    piece_back: Literal["plane", "shell", "mixed"] = Field(
        "mixed",
        description="Mold mode: each piece is its cavity surface and contact walls swept along its direction to "
        "a flat back wall_thickness beyond its highest point (plane: a block that lies flat on a machine bed), or "
        "swept by wall_thickness only (shell: less material, for printing); mixed: flat backs, and a shell back "
        "for a piece whose flat back reaches into the cast or another piece where that frees pieces.",
    )
    accessibility: Literal["off", "exclude"] = Field(
        "off",
        description="Mold mode, experimental: exclude takes every face out of a direction's face sets when its "
        "ray along that direction hits the surface farther than the deviation tolerance (global accessibility, "
        "Sec. 3.4) before the labeling; off (default) leaves them to the verdict's removal check.",
    )
    seam_cost: Literal["length", "hidden"] = Field(
        "length",
        description="Seam cost per edge: its length (Eq. 6), or length times accessibility ** hidden_power "
        "so seams hide in folds and cavities (ambient occlusion, after Filoscia et al.).",
    )
    hidden_power: float = Field(2.0, ge=0.0, le=8.0, description="Exponent of the accessibility weight (hidden seams).")
    ao_rays: int = Field(32, ge=4, le=1024, description="Ambient-occlusion rays per face (hidden seams).")
    build_volume: tuple[float, float, float] | None = Field(
        None,
        description="Largest piece (dx, dy, dz), input units: dz along the piece's direction, dx and dy across "
        "it in either order (C4, Sec. 4.2). Face sets are trimmed so that every piece, wall or base included, fits.",
    )
    unit: Unit = Field("mm", description="Unit of the input file's coordinates.")
    channels: bool = Field(
        True,
        description="Mold mode: cut a sprue with a funnel from each body's highest point in pour orientation and "
        "an air vent from every other persistent local maximum out of the mold (sizes below, in mm whatever the "
        "unit). Skipped, with a warning, when the sprue is wider than a third of the cast's smallest side.",
    )
    pour_direction: tuple[float, float, float] | None = Field(
        None,
        description="Mold mode: the up direction while the mold is filled (any length but zero). Default: the "
        "orientation with the fewest air-trapping maxima, ties to the shortest sprue.",
    )
    shrinkage: float = Field(
        0.0, ge=0.0, le=20.0,
        description="Mold mode: the cast material's linear shrinkage, per cent: the cavity is the cast scaled by "
        "1 + shrinkage / 100 about its bounding-box centre, so that the part shrinks to the input's size.",
    )
    sprue_diameter: float = Field(6.0, gt=0.0, le=1000.0, description="Sprue channel diameter, mm.")
    funnel_diameter: float = Field(15.0, gt=0.0, le=1000.0, description="Pour funnel diameter at the top, mm.")
    vent_diameter: float = Field(1.5, gt=0.0, le=1000.0, description="Air vent diameter, mm.")
    vent_persistence: float = Field(
        1.0, gt=0.0, le=1e6,
        description="A local maximum of the cast gets a vent when the height falls by more than this (mm) before "
        "its region joins a higher one (topological persistence): noise makes no vents.",
    )
    flanges: bool = Field(
        True,
        description="Mold mode: flanges (two lugs meeting in the contact wall's plane, a bolt hole through both) "
        "spread along the seams between neighbouring pieces, where there is room; the report lists the seams "
        "without one (hold those pieces with clamps or straps).",
    )
    keys: bool = Field(
        True,
        description="Mold mode: registration pins on one piece in sockets of its neighbour, on the flanges and "
        "where the pieces touch, at least two per pair of pieces where there is room; the report lists the rest.",
    )
    key_diameter: float = Field(4.0, gt=0.0, le=100.0, description="Registration pin diameter, mm.")
    key_clearance: float = Field(0.2, ge=0.0, le=5.0, description="Gap between a pin and its socket, mm.")
    bolt_diameter: float = Field(3.4, gt=0.0, le=100.0, description="Bolt hole diameter through a flange, mm "
                                 "(3.4: M3 clearance).")
    no_seam: list[Region] = Field(
        default_factory=list,
        max_length=1000,
        description="Regions no seam may touch (Sec. 5.3); checked for feasibility before segmentation.",
    )
    no_deform: list[Region] = Field(
        default_factory=list,
        max_length=1000,
        description="Regions kept exactly as they are: only labels they satisfy without deformation, vertices fixed.",
    )

    @model_validator(mode="after")
    def _channel_sizes(self) -> JobParams:
        if self.pour_direction is not None and not sum(c * c for c in self.pour_direction) > 1e-24:
            raise ValueError(f"pour_direction = {list(self.pour_direction)} has zero length: give a direction")
        if self.funnel_diameter < self.sprue_diameter:
            raise ValueError(f"funnel_diameter = {self.funnel_diameter:g} mm is narrower than sprue_diameter = "
                             f"{self.sprue_diameter:g} mm: the funnel must be at least as wide as the sprue")
        if self.key_clearance >= self.key_diameter / 2:
            raise ValueError(f"key_clearance = {self.key_clearance:g} mm is not below half of key_diameter = "
                             f"{self.key_diameter:g} mm: give a smaller clearance")
        return self

    def check_lengths(self, diag: float) -> None:
        """Every length parameter within a sane range of the mesh (bbox diagonal ``diag``, input units).

        Raises
        ------
        ValueError
            Naming the parameter, its value and the largest one accepted.
        """
        top = MAX_LENGTH_DIAGONALS * diag
        lengths = {"wall_thickness": self.wall_thickness, "contact_width": self.contact_width}
        if self.build_volume is not None:
            lengths.update({f"build_volume[{i}]": v for i, v in enumerate(self.build_volume)})
        for name, v in lengths.items():
            if v is not None and v > top:
                raise ValueError(f"{name} = {v:g} ({self.unit}) is more than {MAX_LENGTH_DIAGONALS:g} times the "
                                 f"mesh's bounding box diagonal ({diag:g}): give at most {top:g}")
        if self.max_deviation is not None and self.max_deviation > diag:
            raise ValueError(f"max_deviation = {self.max_deviation:g} ({self.unit}) is larger than the mesh's "
                             f"bounding box diagonal {diag:g}: give at most the diagonal (default 1% of it)")
