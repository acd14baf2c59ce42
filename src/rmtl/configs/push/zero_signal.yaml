# PRIVILEGED zero-signal control of push/surrogate: the same surrogate with its signal removed.
extends: surrogate.yaml
preset: push/zero_signal
vlm:
  surrogate:
    signal: 0.0
