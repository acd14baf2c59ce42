# PRIVILEGED zero-signal control of sac/pick_place/surrogate: the surrogate's noise, bias and
# geometry with the signal removed.
extends: surrogate.yaml
preset: sac/pick_place/zero_signal
vlm:
  surrogate:
    signal: 0.0
