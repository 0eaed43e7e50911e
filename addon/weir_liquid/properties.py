"""All add-on state, under one ``Object.weir`` PointerProperty."""
import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)

from . import methods

#: Blender 4.5+ warns about a "//" path unless the property says it supports one.
_RELATIVE = ({"PATH_SUPPORTS_BLEND_RELATIVE"}
             if "is_path_supports_blend_relative" in bpy.types.Property.bl_rna.properties
             else set())

ROLES = [
    ("NONE", "None", "Not part of the liquid simulation"),
    ("DOMAIN", "Domain", "The container box: its bounds are the object's bounds"),
    ("FLUID", "Fluid", "A closed mesh filled with liquid at rest"),
    ("OBSTACLE", "Obstacle", "A solid of any shape, static or animated"),
    ("RIGID_BODY", "Rigid Body", "A closed solid that the liquid pushes: floats or sinks"),
    ("INFLOW", "Inflow", "Liquid enters here: a flat mesh (a plane, a circle) emits along its "
     "normal, a closed mesh keeps its inside full"),
    ("OUTFLOW", "Outflow", "A closed mesh that removes the liquid entering it"),
]
METHODS = [(m.name, m.label, m.description) for m in methods.METHODS]


def _role_changed(settings: "WeirSettings", context: bpy.types.Context) -> None:
    """A domain or a fluid source is drawn as a wireframe and not rendered:
    the liquid is shown by the cache objects instead."""
    obj = settings.id_data
    hidden = settings.role in {"DOMAIN", "FLUID", "INFLOW", "OUTFLOW"}
    obj.display_type = "WIRE" if hidden else "TEXTURED"
    obj.hide_render = hidden


class WeirSettings(bpy.types.PropertyGroup):
    """An object's role, and for a domain its settings and bake state."""

    role: EnumProperty(name="Role", items=ROLES, default="NONE", update=_role_changed)
    initial_velocity: FloatVectorProperty(name="Initial Velocity", subtype="VELOCITY",
                                          unit="VELOCITY", size=3)

    inflow_speed: FloatProperty(name="Speed", default=1.0, min=0.001, soft_max=20.0,
                                unit="VELOCITY",
                                description="Of a flat inflow's liquid along its normal")
    inflow_on: BoolProperty(name="Emitting", default=True,
                            description="Whether the inflow emits; keyframe it to switch it "
                            "on and off")

    density: FloatProperty(name="Density", default=500.0, min=1.0, soft_max=20000.0,
                           description="Of a rigid body's solid, kg/m^3 (water: 1000)")
    friction: FloatProperty(name="Friction", default=0.5, min=0.0, max=10.0,
                            description="Of a rigid body's contacts with other solids")
    restitution: FloatProperty(name="Restitution", default=0.1, min=0.0, max=1.0,
                               description="Of a rigid body's contacts: 0 no bounce, 1 all")

    particle_radius: FloatProperty(name="Particle Radius", default=0.025, min=1e-4,
                                   soft_max=0.2, precision=4, unit="LENGTH",
                                   description="Particles sit two radii apart")
    time_step: FloatProperty(name="Time Step", default=0.002, min=1e-6, soft_max=0.01,
                             precision=4, unit="TIME_ABSOLUTE",
                             description="Solver time step in seconds; with Adaptive "
                                         "Steps, the first step")
    adaptive_steps: BoolProperty(name="Adaptive Steps", default=True,
                                 description="Each step as long as the flow allows; a step "
                                             "that fails is taken again at half the size. "
                                             "Off: every step is Time Step long")
    frame_start: IntProperty(name="Start", default=1, description="First baked frame")
    frame_end: IntProperty(name="End", default=50, description="Last baked frame")
    method: EnumProperty(name="Method", items=METHODS, default=methods.NAMES[0])
    material_preset: StringProperty(name="Material", default="",
                                    description="The last preset applied")
    rest_density: FloatProperty(name="Rest Density", default=1000.0, min=1.0,
                                description="kg/m^3")
    kinematic_viscosity: FloatProperty(
        name="Viscosity", default=1e-6, min=0.0, max=1.0, precision=6, step=0.001,
        description="Kinematic viscosity in m^2/s: water 0.000001, olive oil 0.00009, "
                    "honey 0.005")
    surface_tension: FloatProperty(name="Surface Tension", default=0.0, min=0.0,
                                   description="Cohesion coefficient, 0 = none")
    cache_dir: StringProperty(name="Cache", default="//weir_cache", subtype="DIR_PATH",
                              options=_RELATIVE,
                              description="Folder of the scene, meshes and baked frames")
    write_particles: BoolProperty(name="Particles", default=True)
    write_vdb: BoolProperty(name="VDB", default=False)
    write_mesh: BoolProperty(name="Mesh", default=False)
    threads: IntProperty(name="Threads", default=0, min=0, description="0 = all cores")

    bake_status: StringProperty(name="Status", default="")
    bake_progress: FloatProperty(name="Progress", default=0.0, min=0.0, max=1.0,
                                 subtype="FACTOR")
    bake_frame: IntProperty(name="Frame", default=0)
    bake_frames: IntProperty(name="Frames", default=0)
    bake_eta: StringProperty(name="ETA", default="")
    bake_message: StringProperty(name="Message", default="")


CLASSES = (WeirSettings,)


def register() -> None:
    """Register the property group and ``Object.weir``."""
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Object.weir = PointerProperty(type=WeirSettings)


def unregister() -> None:
    """Remove ``Object.weir`` and the property group."""
    del bpy.types.Object.weir
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
