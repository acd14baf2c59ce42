"""The visual domain: make the Fetch scene legible to a VLM without touching its physics.

Applied when the model is compiled (via ``mujoco.MjSpec``): saturated red cube, procedural wood
texture on the table, neutral grey floor and sky, a key light from the front-left plus a softer
fill, and the mocap crosshair hidden. The goal marker is hidden unless the task shows it
(:class:`~rmtl.envs.types.VisualEdits`: a lift task has no goal, and a floating red sphere would
only confuse the VLM; a place or push task shows it in its own colour). Only textures, materials, lights and site colours change, so the compiled physics is
identical (``tests/envs/test_visual.py`` checks same seed + same actions -> same states).
"""

from __future__ import annotations

import numpy as np

CUBE_RGBA = (0.85, 0.04, 0.04, 1.0)
FLOOR_RGBA = (0.50, 0.50, 0.50, 1.0)
SKY_RGB = (0.62, 0.62, 0.62)


def wood_texture(width: int = 256, height: int = 256, seed: int = 0) -> np.ndarray:
    """A procedural wood-grain RGB texture, ``(height, width, 3)`` uint8.

    Rings of a slightly wobbling log section viewed from the side: a sine of the distance to a far
    axis, perturbed by smooth noise, mapped between a light and a dark brown.
    """
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    # Smooth noise from a few random low-frequency sinusoids.
    noise = np.zeros_like(x)
    for _ in range(6):
        fx, fy = rng.uniform(0.5, 3.0, size=2) * 2 * np.pi / np.array([width, height])
        phase = rng.uniform(0, 2 * np.pi)
        noise += np.sin(fx * x + fy * y + phase)
    noise /= 6.0
    rings = np.sin(2 * np.pi * (y / height * 9.0 + 0.6 * noise + 0.02 * x / width))
    t = (0.5 + 0.5 * rings) ** 1.5
    light = np.array([0.72, 0.52, 0.32])
    dark = np.array([0.45, 0.29, 0.15])
    rgb = dark + (light - dark) * t[..., None]
    rgb *= 1.0 + 0.04 * rng.standard_normal((height, width, 1))  # fine grain
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def apply_visual_domain(spec, visual=None) -> None:
    """Edit a Fetch ``mujoco.MjSpec`` in place to the RMTL visual domain (appearance only), with a
    task's :class:`~rmtl.envs.types.VisualEdits` (None: none; the goal marker hidden)."""
    import mujoco

    from rmtl.envs.types import VisualEdits

    visual = visual or VisualEdits()

    mats = {m.name: m for m in spec.materials}
    mats["block_mat"].rgba = CUBE_RGBA
    mats["block_mat"].specular = 0.3
    mats["block_mat"].shininess = 0.4
    mats["floor_mat"].rgba = FLOOR_RGBA

    tex = wood_texture()
    wood = spec.add_texture()
    wood.name = "rmtl_wood"
    wood.type = mujoco.mjtTexture.mjTEXTURE_2D
    wood.width, wood.height, wood.nchannel = tex.shape[1], tex.shape[0], 3
    wood.data = tex.tobytes()
    table = mats["table_mat"]
    table.rgba = (1.0, 1.0, 1.0, 1.0)
    table.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = "rmtl_wood"
    table.texrepeat = (2.0, 2.0)
    table.texuniform = True
    table.specular = 0.1

    for t in spec.textures:
        if t.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX:
            # A flat grey sky; the stock gradient sky leaves green seams at the cube-map edges.
            t.builtin = mujoco.mjtBuiltin.mjBUILTIN_FLAT
            t.rgb1 = SKY_RGB
            t.rgb2 = SKY_RGB

    # The mocap body carries three 1 m long translucent green bars (a crosshair for debugging);
    # they have no collision (contype 0) and would be the most salient lines in every view.
    for body in spec.bodies:
        if body.mocap:
            for geom in body.geoms:
                geom.rgba = (0.0, 0.0, 0.0, 0.0)

    for site in spec.sites:
        if site.name == "target0":
            if not visual.show_goal:
                site.rgba = (0.0, 0.0, 0.0, 0.0)
            else:
                site.rgba = visual.goal_rgba
                if visual.goal_size is not None:
                    site.size = (visual.goal_size, visual.goal_size, visual.goal_size)

    # Lighting for contrast: dim the overhead light, add a key light from the front-left.
    for light in spec.lights:
        if light.name == "light0":
            light.ambient = (0.25, 0.25, 0.25)
            light.diffuse = (0.55, 0.55, 0.55)
            light.specular = (0.2, 0.2, 0.2)
    key = spec.worldbody.add_light()
    key.name = "rmtl_key"
    key.pos = (2.3, 0.2, 1.8)
    key.dir = np.array([-1.0, 0.55, -1.4]) / np.linalg.norm([-1.0, 0.55, -1.4])
    key.diffuse = (0.45, 0.45, 0.45)
    key.specular = (0.15, 0.15, 0.15)
    key.castshadow = False
    # The headlight follows each camera; a low one keeps faces towards the camera readable.
    spec.visual.headlight.ambient = (0.1, 0.1, 0.1)
    spec.visual.headlight.diffuse = (0.25, 0.25, 0.25)


def compile_visual_model(xml_path: str, visual=None):
    """Compile the Fetch XML at ``xml_path`` with the visual domain (and a task's edits) applied."""
    import mujoco

    spec = mujoco.MjSpec.from_file(xml_path)
    apply_visual_domain(spec, visual)
    return spec.compile()
