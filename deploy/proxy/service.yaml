# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand.
# The agents reach the proxy on a node's UDP port; replies leave from the same socket
# (udp_proxy/README.md).
apiVersion: v1
kind: Service
metadata:
  namespace: fleets
  name: demo-proxy
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-proxy
    app.kubernetes.io/component: proxy
spec:
  type: NodePort
  externalTrafficPolicy: Local
  selector:
    app.kubernetes.io/name: cnmpc-fleet-proxy
    app.kubernetes.io/instance: demo
  ports:
  - name: agents
    port: 9000
    targetPort: agents
    protocol: UDP
    nodePort: 30900
  - name: metrics
    port: 9100
    targetPort: metrics
    protocol: TCP
