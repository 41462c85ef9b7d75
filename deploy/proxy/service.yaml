# The agents (outside the cluster) reach the proxy on a node's UDP port 30900; replies leave
# from the same socket, so the robots need no inbound port of their own (udp_proxy/README.md).
apiVersion: v1
kind: Service
metadata:
  name: demo-proxy
  namespace: default
  labels:
    app.kubernetes.io/name: cnmpc-fleet-proxy
    app.kubernetes.io/instance: demo
    app.kubernetes.io/component: proxy
    app.kubernetes.io/part-of: cnmpc-fleet
spec:
  type: NodePort
  externalTrafficPolicy: Local  # keep the agent's own source address (NAT-free replies)
  selector:
    app.kubernetes.io/name: cnmpc-fleet-proxy
    app.kubernetes.io/instance: demo
  ports:
    - {name: agents, port: 9000, targetPort: agents, protocol: UDP, nodePort: 30900}
    - {name: metrics, port: 9100, targetPort: metrics, protocol: TCP}
