"""Task environment, visual domain, camera bank and curriculum start states.

Import the submodules directly (``rmtl.envs.fetch_lift``); they pull in mujoco.
"""
