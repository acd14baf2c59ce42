# PRIVILEGED zero-signal control: the surrogate at its default noise, bias and geometry with the
# signal removed. What the micro-task structure, the rule's switching and the shaping give on
# their own, with no VLM information.
extends: ../surrogate.yaml
preset: surrogate/zero_signal
vlm:
  surrogate:
    signal: 0.0
