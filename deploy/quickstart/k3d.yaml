# k3d quickstart: one server, the proxy's UDP NodePort (chart proxy.nodePort) on the host.
#   k3d cluster create --config deploy/quickstart/k3d.yaml
#   docker build -t cnmpc-fleet:0.1.0 .
#   k3d image import cnmpc-fleet:0.1.0 --cluster cnmpc-fleet
#   helm install demo charts/cnmpc-fleet -n fleets --create-namespace \
#     -f deploy/quickstart/values-quickstart.yaml
# (the same as `k3d cluster create cnmpc-fleet --port 30900:30900/udp@server:0`)
apiVersion: k3d.io/v1alpha5
kind: Simple
metadata:
  name: cnmpc-fleet
servers: 1
agents: 0
ports:
  - port: 127.0.0.1:30900:30900/udp
    nodeFilters:
      - server:0
