# PRIVILEGED zero-signal control of pick_place/surrogate: the same surrogate with its signal removed.
extends: surrogate.yaml
preset: pick_place/zero_signal
vlm:
  surrogate:
    signal: 0.0
