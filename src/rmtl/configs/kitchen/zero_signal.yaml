# The zero-signal control of kitchen/surrogate: the same surrogate with no progress in its scores
# (PRIVILEGED machinery; what the shaping and the curriculum alone learn).
extends: surrogate.yaml
preset: kitchen/zero_signal
vlm:
  surrogate:
    signal: 0.0
