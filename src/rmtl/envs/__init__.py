"""Task environment, visual domain, camera bank and curriculum start states.

Import the submodules directly (``rmtl.envs.fetch``); they pull in mujoco.
"""
