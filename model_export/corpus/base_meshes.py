"""The 900 real CC0 object meshes, grouped by name keyword into coarse classes.

The meshes (``base-meshes-2048.npz``, from thebasemesh.com via M3-org/base-meshes) are one
instance per object type, so instance classes would have a single member each. They are grouped
instead into ten coarse classes by what the object *is*, which for these models also decides
its overall shape:

- ``real_furniture``: seats, tables, shelving, cabinets, racks, cushions (boxy supports).
- ``real_kitchenware``: tableware, cutlery, cookware, kitchen appliances and lab glassware
  (thin-walled vessels and flat utensils).
- ``real_containers``: bottles, jars, cans, barrels, bins, boxes, crates, baskets, packaging.
- ``real_tools_weapons``: hand tools, garden tools, writing tools and blades and hafted weapons;
  merged because both are elongated handles with a working head or blade.
- ``real_architecture``: mouldings, kerbs, tiles, bricks, columns, doors, gates, fences,
  trellises, street furniture, headstones, grates (extruded profiles and slabs).
- ``real_flat_panels``: frames, posters, signs, plaques, boards, books, cards, tags, scrolls.
- ``real_symbols``: flat extruded icons and glyphs (UI icons, reticles, stars, notes, marks).
- ``real_food_nature``: fruit, food, rocks, logs, shells, leaves, antlers and animal parts.
- ``real_electronics_instruments``: computers, screens, phones, switches, lights and musical
  instruments (small boxy devices and instrument bodies).
- ``real_hardware``: small fasteners and fittings: screws, nuts, rings, keys, coins, clips,
  hinges, knobs, dice, gems, corks, valve wheels.

A name is matched by its ``_``-separated tokens (numeric suffixes ignored) against each group's
keywords in the order above, the first match winning; multi-word keywords match as substrings.
``_NAME_GROUPS`` settles the names the keywords would misplace. Names that fit no group are
dropped rather than gathered into a residual class, because a "miscellaneous" class has no shape
in common to learn: footwear and clothing accessories, sports goods and toys (skateboards, bats,
a water pistol), ornaments, wheels and tyres, candles, a globe, an abacus and the like; some of
them (``rocket_toy``, ``skiff``, ``spring``, ``hex_dumbbell``, ``dashed_torus``) would also
blur procedural families of the same shape. :func:`dropped_names` lists them: 77 of the 900,
leaving 823 meshes in the ten groups.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

_KEYWORDS: dict[str, str] = {
    "real_furniture": "chair stool bench table desk shelf shelving shelves bookcase cabinet drawers"
    " locker cubicle wine_rack cushion bolster bed sofa clothes_rail towel_rail towel_holder"
    " coat_hook letter_rack",
    "real_kitchenware": "bowl plate dish cup mug glass goblet jug decanter teapot spoon fork knife"
    " cleaver ladle spatula whisk fish_slice tray tin chopping_board rolling_pin mortar cake_stand"
    " egg_cup salt_shaker toaster microwave funnel kitchen_tap pastry_brush flask beaker test_tube"
    " petri_dish pipette sponge oven_glove cupcake_case",
    "real_containers": "bottle jar can canned canister barrel bin bucket box crate basket carton"
    " bag tube pallet skip urn pottery vase planter flower_pot dispenser capsule pill cartridge"
    " packet wine_box blister_pack cleaning_spray toilet_roll paper_tidy tealight",
    "real_tools_weapons": "hammer saw chisel screwdriver spanner pliers clamp trowel shovel rake"
    " garden_fork hand_fork axe crowbar allen_key bradawl brush broom mop plunger paint_roller"
    " float mallet tongs poker edging scythe tweezers sledgehammer anvil bellows companion_set"
    " stapler comb toothbrush razor pen pencil crayon paintbrush ladder flint_tool sword dagger"
    " gladius halberd mace spear arrowhead shuriken bullet cannon armour shield knuckle_duster"
    " sai kakute khukuri dart arrow",
    "real_architecture": "architrave cornice skirting coping capping kerb ridge_tile tile brick"
    " block column pillar spindle newel handrail rail I_beam twist corrugated plinth obelisk"
    " chimney staddle onlay arch archway door gate fence trellis railing barrier bollard bridge"
    " fountain lantern torii headstone tomb paving grate grating drain vent staircase podium"
    " statue_base post stake guardrail awning cycle_rack cycle_stand speed_bump t_wall"
    " traffic_cone fire_pit bird_bath brazier flambeaux plumbers_pipe faucet pyramid_spike",
    "real_flat_panels": "painting_frame photo_frame picture_frame poster sign plaque noticeboard"
    " panel chalkboard banner clipboard calendar book card folder ticket sticky_note paper_pad"
    " scroll tag menu_stand",
    "real_symbols": "icon reticle banner_ui star checkmark question_mark exclamation_mark"
    " speech_bubble note peace_sign wifi lightning_bolt health x chevron radioactive snowflake"
    " crescent_moon location_marker logo starburst",
    "real_food_nature": "apple avocado lemon mushroom acorn pizza cheeseburger bread cheese salmon"
    " waffle chocolate lolly lollipop candy_cane cake rock log stick firewood shell leaf lily_pad"
    " feather antler horn skull head snake insect dragonfly fish_bone dirt_pile water_drip",
    "real_electronics_instruments": "computer keyboard mouse screen monitor tv speaker phone"
    " walkie_talkie controller usb socket switch circuit_breaker fuse_box smoke_detector alarm"
    " guitar violin piano glockenspiel kalimba drum_stick fretboard plectrum vinyl cd audio_jack"
    " bell lightbulb light fluorescent chandelier lighter",
    "real_hardware": "screw nut ring key coin clip pin hinge knob button latch chain hook"
    " paperclip magnet padlock dice gem diamond crystal peg toggle handle closure cork"
    " valve_wheel ship_wheel keycap horse_bit horse_shoe needle shoelace_end wax_seal ingot",
}

_NAME_GROUPS: dict[str, str | None] = {
    "desk_lamp": "real_electronics_instruments",
    "hand_bell": "real_electronics_instruments",
    "lamp_post_01": "real_architecture",
    "glasses_frames_01": None,  # spectacles: neither glassware nor a picture frame
    "honk_honk_horn": "real_electronics_instruments",
    "vintage_horn": "real_electronics_instruments",
    "deer_head": "real_food_nature",
    "tent_peg_01": "real_hardware",
    "tent_peg_02": "real_hardware",
    "clothes_peg": "real_hardware",
    "cartoon_controller": "real_electronics_instruments",
    "game_cartridge_01": "real_electronics_instruments",
    "paint_tube_01": "real_containers",
    "paint_tube_02": "real_containers",
    "staple": "real_hardware",
    "violin_bow": "real_electronics_instruments",
    "cosmetic_tube": "real_containers",
    "pastry_brush": "real_kitchenware",
    "fireplace_brush": "real_tools_weapons",
    "butter_knife": "real_kitchenware",
    "kitchen_knife": "real_kitchenware",
    "craft_knife": "real_tools_weapons",
    "throwing_knife": "real_tools_weapons",
    "stack_of_breeze_blocks": "real_architecture",
    "stack_of_coins": "real_hardware",
    "desk_calendar": "real_flat_panels",
    "table_tennis_paddle": None,  # sports goods are dropped
    "dart_board": None,
    "bowling_pin": None,
    "peg_person": None,  # a toy
    "decorative_shelf_bracket": "real_hardware",
    "garden_fork": "real_tools_weapons",
    "hand_fork": "real_tools_weapons",
    "magnifying_glass": "real_tools_weapons",
    "neck_plate_armour": "real_tools_weapons",
    "cardboard_produce_tray": "real_containers",
    "fuse_box": "real_electronics_instruments",
    "digger_bucket": "real_tools_weapons",
    "architrave_pencil_round": "real_architecture",
    "shield_icon": "real_symbols",
    "peace_sign": "real_symbols",
    "pen_tidy": "real_containers",
    "door_handle": "real_hardware",
    "door_knob": "real_hardware",
    "door_stop_wedge": "real_hardware",
    "door_hanger": "real_flat_panels",
    "cast_iron_log_burner": "real_architecture",
    "drum_stick": "real_electronics_instruments",
    "dynamite_stick": None,
    "dynamite_stick_bundle": None,
    "flat_head_screw": "real_hardware",
    "screw_head": "real_hardware",
    "usb_stick": "real_electronics_instruments",
    "hacksaw_01": "real_tools_weapons",
    "hacksaw_02": "real_tools_weapons",
    "stepstool": "real_furniture",
    "cotton_reel": "real_hardware",
    "dome": "real_architecture",
    "wall_clock": "real_electronics_instruments",
}

BASE_MESH_GROUPS: tuple[str, ...] = tuple(_KEYWORDS)
"""The coarse classes, in the order that fixes their class indices after the procedural ones."""

GROUP_KEYWORDS: Mapping[str, frozenset[str]] = MappingProxyType(
    {group: frozenset(words.split()) for group, words in _KEYWORDS.items()}
)


def group_of(name: str) -> str | None:
    """The coarse class of a base-mesh object type, or None for a name that fits no group."""
    if name in _NAME_GROUPS:
        return _NAME_GROUPS[name]
    tokens = [t for t in name.split("_") if not t.isdigit()]
    joined = "_".join(tokens)
    for group, keywords in GROUP_KEYWORDS.items():
        for keyword in keywords:
            if ("_" in keyword and keyword in joined) or keyword in tokens:
                return group
    return None


@dataclass(frozen=True)
class BaseMeshes:
    """The grouped real meshes.

    Attributes
    ----------
    points : (M, 2048, 3) float32, unitless, zero mean, inside the unit ball, z up
    names : (M,) str, object type of every mesh
    groups : (M,) str, coarse class of every mesh (dropped names are absent)
    """

    points: NDArray[np.float32]
    names: NDArray[np.str_]
    groups: NDArray[np.str_]


def load_base_meshes(path: Path) -> BaseMeshes:
    """Load ``base-meshes-2048.npz`` and keep the meshes whose name falls into a group."""
    with np.load(path, allow_pickle=False) as data:
        points, names = data["points"], data["names"].astype(str)
    groups = np.array([group_of(n) or "" for n in names])
    keep = groups != ""
    return BaseMeshes(points[keep].astype(np.float32), names[keep], groups[keep])


def dropped_names(path: Path) -> tuple[str, ...]:
    """The object types in the file that fit no group, sorted."""
    with np.load(path, allow_pickle=False) as data:
        return tuple(sorted(n for n in data["names"].astype(str) if group_of(n) is None))
