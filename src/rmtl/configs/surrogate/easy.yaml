# PRIVILEGED surrogate, easier setting: three times the signal, half the noise, bias and cross-talk.
extends: ../surrogate.yaml
preset: surrogate/easy
vlm:
  surrogate:
    signal: 0.06
    noise: 0.005
    bias: 0.005
    crosstalk: 0.25
