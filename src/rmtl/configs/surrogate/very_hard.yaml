# PRIVILEGED surrogate, very hard setting: half the hard setting's signal, the same noise and bias.
extends: ../surrogate.yaml
preset: surrogate/very_hard
vlm:
  surrogate:
    signal: 0.005
    noise: 0.02
    bias: 0.02
