# Table 10.1 (nonlinear) of Takacs, Rudas, Haidegger, per 20x20 mm beef-liver specimen.
# Load with: tissue-sim simulate --model wiechert-nonlinear --params config/takacs-nonlinear.yaml ...
model: wiechert-nonlinear
per_area: false
parameters:
  k0: 2.03        # N/m
  k1: 0.438       # N/m
  k2: 0.102       # N/m
  b1: 5073.0      # N*s/m
  b2: 39.24       # N*s/m
  kappa0: 909.9   # 1/m
  kappa1: 1522.0  # 1/m
  kappa2: 81.18   # 1/m
