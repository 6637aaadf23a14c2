"""robosuite environments built in this repository, for the paper's tasks that robosuite does not ship (MimicGen's
environments and meshes cannot be installed here): the objects are MuJoCo primitives put together in code
(:class:`Part` lists turned into robosuite ``CompositeObject`` s), the scene is robosuite's ``TableArena`` with one
Panda, exactly as robosuite's own single-arm tasks build it.

Importing this module registers the environment classes with robosuite (its environment metaclass does so for every
subclass), so ``robosuite.make(env_name="SdpThreading", ...)`` (and ``SdpThreePieceAssembly``) finds them;
:mod:`sdp.envs.robosuite.tasks` imports a task's module before the environment is made.

Frames: every object is described in its own body frame (metres; the origin at the centre of its bounding box unless
said otherwise). Static objects (``joints=None``) are bodies of the world whose pose the task writes into the compiled
model per episode, in the table frame (as ``rs-square`` moves robosuite's pegs), so they stand on the tilted top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.objects import CompositeBodyObject, CompositeObject
from robosuite.models.tasks import ManipulationTask

__all__ = ["Part", "composite", "needle_parts", "ring_tripod_parts", "assembly_base_parts", "assembly_piece1_parts",
           "assembly_piece2_parts", "coffee_machine", "coffee_pod_parts", "TableScene", "SdpThreading",
           "SdpThreePieceAssembly", "SdpCoffee", "NEEDLE", "RING", "ASSEMBLY", "COFFEE"]


@dataclass(frozen=True)
class Part:
    """One primitive of a composite object: MuJoCo ``kind`` (``box``, ``capsule``, ``cylinder``), its ``size`` (MuJoCo
    half sizes), position ``pos`` (3,) in the object frame, orientation ``quat`` (w, x, y, z), colour, name and
    sliding friction (``None``: MuJoCo's default)."""

    kind: str
    size: tuple
    pos: tuple
    name: str
    rgba: tuple = (0.5, 0.5, 0.5, 1.0)
    quat: tuple = (1.0, 0.0, 0.0, 0.0)
    friction: float | None = None


def composite(name: str, parts: list[Part], half_size, density: float, free: bool = True,
              solref=(0.02, 1.0)) -> CompositeObject:
    """A robosuite object of ``parts`` (collision and visual geoms alike) with bounding half size ``half_size``; a free
    joint when ``free``, else a static body (no joint)."""
    return CompositeObject(
        name=name, total_size=list(half_size), geom_types=[p.kind for p in parts],
        geom_sizes=[tuple(p.size) for p in parts], geom_locations=[tuple(p.pos) for p in parts],
        geom_quats=[tuple(p.quat) for p in parts], geom_names=[p.name for p in parts],
        geom_rgbas=[list(p.rgba) for p in parts],
        geom_frictions=[None if p.friction is None else (p.friction, 5e-3, 1e-4) for p in parts],
        density=density, solref=solref, locations_relative_to_center=True, joints="default" if free else None,
        obj_types="all")


# ---- threading ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class NeedleSize:
    """The needle (MimicGen's Threading: a 1 x 1 x 12 cm shaft from one face of a 4 cm handle cube). Body frame: the
    centre of the bounding box, the shaft along ``-x`` (tip at ``x = -0.08``), the handle at ``+x``."""

    shaft_half: tuple = (0.06, 0.005, 0.005)
    handle_half: float = 0.02

    @property
    def shaft_centre(self) -> float:
        return -self.handle_half  # x of the shaft's centre

    @property
    def handle_centre(self) -> float:
        return self.shaft_half[0]  # x of the handle's centre

    @property
    def tip(self) -> float:
        return -(self.shaft_half[0] + self.handle_half)

    @property
    def root(self) -> float:
        return self.shaft_half[0] - self.handle_half  # x where the shaft meets the handle


@dataclass(frozen=True)
class RingSize:
    """The ring on its tripod (MimicGen's Threading: a square ring, 2.4 cm outside, a 1.6 cm square hole, 1 cm deep
    along its axis, its centre 18.8 cm above the table). Body frame: origin on the table top below the ring, ``z`` up,
    the hole's axis along ``x``."""

    outer_half: float = 0.012
    hole_half: float = 0.008
    depth_half: float = 0.005
    height: float = 0.188
    post_half: float = 0.005
    leg_radius: float = 0.008
    leg_spread: float = 0.045  # metres from the post to a foot
    hub: float = 0.06  # height where the legs meet the post


NEEDLE = NeedleSize()
RING = RingSize()
_DARK_WOOD = (0.36, 0.22, 0.12, 1.0)
_LIGHT_WOOD = (0.80, 0.65, 0.42, 1.0)
_RING_COLOUR = (0.85, 0.15, 0.10, 1.0)


def needle_parts(n: NeedleSize = NEEDLE) -> list[Part]:
    """The needle's shaft and handle (low-friction shaft, as MimicGen's, for an easy slide through the ring)."""
    h = n.handle_half
    return [Part("box", n.shaft_half, (n.shaft_centre, 0.0, 0.0), "shaft", _DARK_WOOD, friction=0.3),
            Part("box", (h, h, h), (n.handle_centre, 0.0, 0.0), "handle", _DARK_WOOD)]


def _axis_quat(direction) -> tuple:
    """Quaternion (w, x, y, z) turning ``z`` onto the unit vector ``direction`` (capsules lie along their ``z``)."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    axis = np.cross([0.0, 0.0, 1.0], d)
    s, c = np.linalg.norm(axis), float(d[2])
    if s < 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    half = np.arctan2(s, c) / 2
    v = axis / s * np.sin(half)
    return (float(np.cos(half)), float(v[0]), float(v[1]), float(v[2]))


def ring_tripod_parts(r: RingSize = RING) -> list[Part]:
    """The ring (four bars around the hole, low friction), the post under it and three capsule legs from the hub on
    the post out to the table (:class:`RingSize`'s frame: origin on the table top below the ring)."""
    bar = (r.outer_half - r.hole_half) / 2  # half thickness of a bar
    mid = r.hole_half + bar
    parts = [Part("box", (r.depth_half, r.outer_half, bar), (0.0, 0.0, r.height + s * mid), f"ring_{k}",
                  _RING_COLOUR, friction=0.3) for k, s in enumerate((1, -1))]
    parts += [Part("box", (r.depth_half, bar, r.hole_half), (0.0, s * mid, r.height), f"ring_{k + 2}",
                   _RING_COLOUR, friction=0.3) for k, s in enumerate((1, -1))]
    post_top, post_bottom = r.height - r.outer_half, r.hub - r.leg_radius
    parts.append(Part("box", (r.post_half, r.post_half, (post_top - post_bottom) / 2),
                      (0.0, 0.0, (post_top + post_bottom) / 2), "post", _LIGHT_WOOD))
    for k in range(3):
        a = 2 * np.pi * k / 3 + np.pi  # one leg along -x, two beside it
        foot = np.array([r.leg_spread * np.cos(a), r.leg_spread * np.sin(a), r.leg_radius])
        top = np.array([0.0, 0.0, r.hub])
        d = top - foot
        parts.append(Part("capsule", (r.leg_radius, float(np.linalg.norm(d)) / 2), tuple((foot + top) / 2),
                          f"leg_{k}", _LIGHT_WOOD, quat=_axis_quat(d)))
    return parts


def ring_tripod_half_size(r: RingSize = RING) -> tuple:
    """Half size of the tripod's bounding box (robosuite's bookkeeping; the body origin is on the table, not at its
    centre)."""
    return (r.leg_spread + r.leg_radius, r.leg_spread + r.leg_radius, (r.height + r.outer_half) / 2)


# ---- three-piece assembly ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AssemblySize:
    """The three pieces (MimicGen's ThreePieceAssembly D0): a base plate 19 x 19 x 3.8 cm with an 11.4 cm square hole
    through it; piece 1, a 10.2 x 10.2 x 3.4 cm slab with a ridge 3.4 cm wide and 6.8 cm tall across its top; piece
    2, a 12 x 12 x 12 cm block with a slot 4 cm wide and 8 cm deep along its underside and a 4 cm knob on top. The slab
    has 6 mm of clearance on each side in the hole, the ridge 3 mm in the slot. Body frames: origin at the centre of
    the bottom face, ``z`` up; the ridge and the slot along ``x``."""

    base_half: float = 0.095
    hole_half: float = 0.057
    base_height: float = 0.038
    slab_half: float = 0.051
    slab_height: float = 0.034
    ridge_half_width: float = 0.017
    ridge_height: float = 0.068
    block_half: float = 0.06
    slot_half_width: float = 0.02
    slot_height: float = 0.08
    top_height: float = 0.04
    knob_half: float = 0.02


ASSEMBLY = AssemblySize()
_BASE_COLOUR = (0.45, 0.30, 0.20, 1.0)
_PIECE1_COLOUR = (0.80, 0.20, 0.15, 1.0)
_PIECE2_COLOUR = (0.20, 0.40, 0.80, 1.0)


def assembly_base_parts(z: AssemblySize = ASSEMBLY) -> list[Part]:
    """Four bars around the square hole."""
    w = (z.base_half - z.hole_half) / 2  # half width of a bar
    mid, h = z.hole_half + w, z.base_height / 2
    return ([Part("box", (z.base_half, w, h), (0.0, s * mid, h), f"bar_{k}", _BASE_COLOUR)
             for k, s in enumerate((1, -1))]
            + [Part("box", (w, z.hole_half, h), (s * mid, 0.0, h), f"bar_{k + 2}", _BASE_COLOUR)
               for k, s in enumerate((1, -1))])


def assembly_piece1_parts(z: AssemblySize = ASSEMBLY) -> list[Part]:
    """The slab and its ridge."""
    return [Part("box", (z.slab_half, z.slab_half, z.slab_height / 2), (0.0, 0.0, z.slab_height / 2), "slab",
                 _PIECE1_COLOUR),
            Part("box", (z.slab_half, z.ridge_half_width, z.ridge_height / 2),
                 (0.0, 0.0, z.slab_height + z.ridge_height / 2), "ridge", _PIECE1_COLOUR)]


def assembly_piece2_parts(z: AssemblySize = ASSEMBLY) -> list[Part]:
    """The two walls beside the slot, the top layer and the knob."""
    wall = (z.block_half - z.slot_half_width) / 2
    mid = z.slot_half_width + wall
    parts = [Part("box", (z.block_half, wall, z.slot_height / 2), (0.0, s * mid, z.slot_height / 2), f"wall_{k}",
                  _PIECE2_COLOUR) for k, s in enumerate((1, -1))]
    top = z.slot_height + z.top_height / 2
    parts.append(Part("box", (z.block_half, z.block_half, z.top_height / 2), (0.0, 0.0, top), "top", _PIECE2_COLOUR))
    parts.append(Part("box", (z.knob_half,) * 3, (0.0, 0.0, z.slot_height + z.top_height + z.knob_half), "knob",
                      _PIECE2_COLOUR))
    return parts


# ---- coffee ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CoffeeSize:
    """The coffee machine and its pod (MimicGen's Coffee D0, built from boxes and cylinders). Machine frame: origin on
    the table top at the centre of the body's footprint, ``z`` up, the front (the pod holder's side) along ``+y``.

    - Body: a 17.3 x 20.1 x 22.1 cm box (MimicGen's body mesh's bounding box); a drip tray 2 cm high, 10 cm deep in
      front of it.
    - Pod holder: a cup of 2.95 cm outer and 2.5 cm inner radius, 5.6 cm tall with a 5 mm floor (MimicGen's), its
      wall 16 boxes; it hangs in front of the body on a bracket, its top just under the closed lid.
    - Lid: a 5.9 x 8.8 x 1.9 cm plate over the holder on a hinge along the front edge of the body (axis ``x``, 2 cm in
      front of the body, at the lid's mid-height), 0 (closed) to 120 degrees (MimicGen's range), damping 0.005 (its),
      and dry friction ``lid_friction`` N m, so that the lid stays where it is put on a tilted table (MimicGen's lid
      rests on its joint limit under gravity, which a tilted table can undo).
    - Pod: a cylinder of 2 cm radius under a lip of 2.3 cm radius and 8 mm, 4.62 cm tall in all (MimicGen's pod is a
      mesh with a 4.86 cm wide bounding box, 4.62 cm tall, the lip widest): 2 mm of clearance on each side at the lip,
      5 mm at the body. Pod frame: origin at its centre, ``z`` along its axis.
    """

    body_half: tuple = (0.0865, 0.1005, 0.1105)
    tray_half: tuple = (0.0865, 0.05, 0.01)
    lid_half: tuple = (0.0295, 0.044, 0.0095)
    lid_gap: float = 0.02  # metres between the body's front and the hinge (the lid opens past the body's edge)
    lid_rise: float = 0.005  # metres of the closed lid's top above the body's top
    lid_range: float = 2 * np.pi / 3
    lid_friction: float = 0.03
    cup_outer: float = 0.0295
    cup_inner: float = 0.025
    cup_height: float = 0.056
    cup_floor: float = 0.005
    cup_walls: int = 16
    bracket_half: tuple = (0.01, 0.01305, 0.005)
    pod_radius: float = 0.02
    lip_radius: float = 0.023
    lip_height: float = 0.008
    pod_height: float = 0.0462

    @property
    def front(self) -> float:
        return self.body_half[1]

    @property
    def hinge(self) -> np.ndarray:
        """The hinge axis's point in the machine frame (the axis is along ``x``)."""
        return np.array([0.0, self.front + self.lid_gap, self.lid_top - self.lid_half[2]])

    @property
    def lid_top(self) -> float:
        return 2 * self.body_half[2] + self.lid_rise

    @property
    def lid_bottom(self) -> float:
        return self.lid_top - 2 * self.lid_half[2]

    @property
    def cup_centre(self) -> np.ndarray:
        """The holder's axis at its floor's top (machine frame): where a seated pod's bottom rests."""
        y = self.front + 2 * self.bracket_half[1] + self.cup_outer
        return np.array([0.0, y, self.lid_bottom - self.cup_height + self.cup_floor])


COFFEE = CoffeeSize()
_MACHINE_COLOUR = (0.15, 0.15, 0.17, 1.0)
_HOLDER_COLOUR = (0.80, 0.15, 0.10, 1.0)
_LID_COLOUR = (0.75, 0.75, 0.78, 1.0)
_POD_COLOUR = (0.84, 0.84, 0.84, 1.0)


def coffee_pod_parts(c: CoffeeSize = COFFEE) -> list[Part]:
    """The pod's body and its lip (high friction, as MimicGen's, so that it does not turn in the fingers)."""
    body_h = c.pod_height - c.lip_height
    return [Part("cylinder", (c.pod_radius, body_h / 2), (0.0, 0.0, -c.pod_height / 2 + body_h / 2), "body",
                 _POD_COLOUR, friction=1.0),
            Part("cylinder", (c.lip_radius, c.lip_height / 2), (0.0, 0.0, c.pod_height / 2 - c.lip_height / 2),
                 "lip", _POD_COLOUR, friction=1.0)]


def _holder_parts(c: CoffeeSize) -> list[Part]:
    """The holder (its floor and wall boxes around the axis) and the bracket that holds it to the body."""
    centre = c.cup_centre
    floor_z = centre[2] - c.cup_floor / 2
    parts = [Part("cylinder", (c.cup_outer, c.cup_floor / 2), (0.0, centre[1], floor_z), "cup_floor",
                  _HOLDER_COLOUR)]
    thick = (c.cup_outer - c.cup_inner) / 2
    mid = c.cup_inner + thick
    along = c.cup_outer * np.tan(np.pi / c.cup_walls)
    wall_z = c.lid_bottom - c.cup_height / 2
    for k in range(c.cup_walls):
        a = 2 * np.pi * k / c.cup_walls
        parts.append(Part("box", (thick, along, c.cup_height / 2),
                          (mid * np.cos(a), centre[1] + mid * np.sin(a), wall_z), f"cup_{k}", _HOLDER_COLOUR,
                          quat=(float(np.cos(a / 2)), 0.0, 0.0, float(np.sin(a / 2)))))
    b = c.bracket_half
    parts.append(Part("box", b, (0.0, c.front + b[1], c.lid_bottom - b[2]), "bracket", _MACHINE_COLOUR))
    return parts


def coffee_machine(name: str = "machine", c: CoffeeSize = COFFEE) -> CompositeBodyObject:
    """The machine (a static body of the world: body, drip tray, bracket and holder) with the lid as a child body on
    its hinge (joint ``{name}_lid_root_joint0``; 0 is closed)."""
    bh, th = c.body_half, c.tray_half
    frame = [Part("box", bh, (0.0, 0.0, bh[2]), "body", _MACHINE_COLOUR),
             Part("box", th, (0.0, c.front + th[1], th[2]), "tray", _MACHINE_COLOUR), *_holder_parts(c)]
    extent = c.front + 2 * th[1]
    half = ((bh[0], (extent + bh[1]) / 2, c.lid_top / 2))
    base = composite("frame", frame, half, density=500.0, free=False)
    lid = composite("lid", [Part("box", c.lid_half, (0.0, 0.0, 0.0), "plate", _LID_COLOUR)], c.lid_half,
                    density=500.0, free=False)
    hinge = dict(type="hinge", axis="1 0 0", pos=f"0 {-c.lid_half[1]} 0", limited="true",
                 range=f"0 {c.lid_range}", damping="0.005", frictionloss=str(c.lid_friction))
    lid_centre = c.hinge + np.array([0.0, c.lid_half[1], 0.0])
    return CompositeBodyObject(name=name, objects=[base, lid], object_locations=[(0.0, 0.0, 0.0), tuple(lid_centre)],
                               joints=None, body_joints={"lid_root": [hinge]})


# ---- environments ---------------------------------------------------------------------------------------------------
class TableScene(ManipulationEnv):
    """One Panda at robosuite's table (0.8 x 0.8 m top, 0.8 m high, as robosuite's Lift and MimicGen's tasks) with the
    objects of :meth:`make_objects`; no placement sampler (the task places the objects) and a sparse reward of
    :meth:`_check_success` (``False``: the tasks judge success in the table frame themselves)."""

    TABLE_FULL_SIZE = (0.8, 0.8, 0.05)
    TABLE_FRICTION = (1.0, 5e-3, 1e-4)

    def __init__(self, robots, use_object_obs: bool = False, **kwargs):
        self.table_full_size = self.TABLE_FULL_SIZE
        self.table_offset = np.array((0.0, 0.0, 0.8))
        self.objects: dict[str, CompositeObject] = {}
        super().__init__(robots=robots, **kwargs)

    def make_objects(self) -> dict[str, CompositeObject]:
        raise NotImplementedError

    def _load_model(self):
        super()._load_model()
        robot = self.robots[0].robot_model
        robot.set_base_xpos(robot.base_xpos_offset["table"](self.table_full_size[0]))
        arena = TableArena(table_full_size=self.table_full_size, table_friction=self.TABLE_FRICTION,
                           table_offset=self.table_offset)
        arena.set_origin([0, 0, 0])
        self.objects = self.make_objects()
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[r.robot_model for r in self.robots],
                                      mujoco_objects=list(self.objects.values()))

    def _setup_references(self):
        super()._setup_references()
        self.obj_body_id = {k: self.sim.model.body_name2id(o.root_body) for k, o in self.objects.items()}

    def reward(self, action=None):
        return float(self._check_success())

    def _check_success(self):
        return False


class SdpThreading(TableScene):
    """The Threading scene: the needle (free, 7.6 g as MimicGen's density 100 kg/m^3 gives) and the ring tripod
    (static)."""

    def make_objects(self):
        return {"needle": composite("needle", needle_parts(), (0.08, 0.02, 0.02), density=100.0),
                "tripod": composite("tripod", ring_tripod_parts(), ring_tripod_half_size(), density=100.0,
                                    free=False)}


class SdpThreePieceAssembly(TableScene):
    """The Three-piece assembly scene: the base (static: MimicGen's weighs 8.8 kg, density 10000 kg/m^3) and the two
    pieces (free, density 100 kg/m^3: 59 g and 141 g)."""

    def make_objects(self):
        z = ASSEMBLY
        return {"base": composite("base", assembly_base_parts(), (z.base_half, z.base_half, z.base_height / 2),
                                  density=100.0, free=False),
                "piece_1": composite("piece_1", assembly_piece1_parts(),
                                     (z.slab_half, z.slab_half, (z.slab_height + z.ridge_height) / 2), density=100.0),
                "piece_2": composite("piece_2", assembly_piece2_parts(),
                                     (z.block_half, z.block_half, (z.slot_height + z.top_height) / 2 + z.knob_half),
                                     density=100.0)}


class SdpCoffee(TableScene):
    """The Coffee scene: the machine (static, its lid on a hinge) and the pod (free, density 100 kg/m^3 as MimicGen's:
    6 g)."""

    def make_objects(self):
        c = COFFEE
        return {"machine": coffee_machine("machine"),
                "pod": composite("pod", coffee_pod_parts(), (c.lip_radius, c.lip_radius, c.pod_height / 2),
                                 density=100.0)}
