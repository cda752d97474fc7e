# Table 4, row "GR00T N1.5 backbone (no demonstrations)": the plain backbone.
#
#   dcvla train experiments/ablations/no_demo.yaml
name: ablations/no_demo
base: _base.yaml
method:
  type: no_demo
