# PRIVILEGED surrogate, harder setting: half the signal, twice the noise and bias.
extends: ../surrogate.yaml
preset: surrogate/hard
vlm:
  surrogate:
    signal: 0.01
    noise: 0.02
    bias: 0.02
