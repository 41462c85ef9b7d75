# Helm values of the kind and k3d quickstarts: the image loaded into the cluster by
# `kind load docker-image` / `k3d image import` (never pulled), a 10-agent Fleet.
image:
  pullPolicy: Never
fleet:
  create: true
  spec:
    agents: 10
