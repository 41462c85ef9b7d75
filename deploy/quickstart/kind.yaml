# kind quickstart: one node, the proxy's UDP NodePort (chart proxy.nodePort) on the host.
#   kind create cluster --name cnmpc-fleet --config deploy/quickstart/kind.yaml
#   docker build -t cnmpc-fleet:0.1.0 .
#   kind load docker-image cnmpc-fleet:0.1.0 --name cnmpc-fleet
#   helm install demo charts/cnmpc-fleet -n fleets --create-namespace \
#     -f deploy/quickstart/values-quickstart.yaml
# Agents (fleet sim) then talk to 127.0.0.1:30900/udp.
kind: Cluster
apiVersion: kind.x-k8s.io/v1alpha4
name: cnmpc-fleet
nodes:
  - role: control-plane
    extraPortMappings:
      - containerPort: 30900
        hostPort: 30900
        listenAddress: "127.0.0.1"
        protocol: UDP
