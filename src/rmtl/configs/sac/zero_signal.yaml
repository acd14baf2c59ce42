# PRIVILEGED zero-signal control of sac/surrogate: the surrogate at its default noise, bias and
# geometry with the signal removed -- what the micro-task structure, the rule and the shaping give
# an off-policy worker with no VLM information.
extends: surrogate.yaml
preset: sac/zero_signal
vlm:
  surrogate:
    signal: 0.0
