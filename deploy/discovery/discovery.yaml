# The Fast DDS discovery server of Fleet `demo`: every ROS pod of the Fleet (its CNMPCs, the
# proxy, the planner) sets ROS_DISCOVERY_SERVER=demo-discovery.default.svc:11811 and finds its
# peers through it, no multicast needed. `fleet discovery-server` execs the ROS wheels'
# fast-discovery-server with LD_LIBRARY_PATH set (cnmpc_fleet/ros/discovery_server.py).
# The Service's name is `<fleet>-discovery` in the Fleet's namespace: the operator points the
# CNMPC pods at that name (cnmpc_fleet.contracts.discovery_server).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: demo-discovery
  namespace: default
  labels:
    app.kubernetes.io/name: cnmpc-fleet-discovery
    app.kubernetes.io/instance: demo
    app.kubernetes.io/component: discovery
    app.kubernetes.io/part-of: cnmpc-fleet
spec:
  replicas: 1  # a second server would need its own ROS_DISCOVERY_SERVER slot
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-discovery
      app.kubernetes.io/instance: demo
  template:
    metadata:
      labels:
        app.kubernetes.io/name: cnmpc-fleet-discovery
        app.kubernetes.io/instance: demo
        app.kubernetes.io/component: discovery
        app.kubernetes.io/part-of: cnmpc-fleet
    spec:
      nodeSelector:
        cnmpc-fleet.io/role: system
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: discovery
          image: cnmpc-fleet:0.1.0
          args: ["discovery-server", "--listen", "0.0.0.0:11811"]
          ports:
            - {name: discovery, containerPort: 11811, protocol: UDP}
          resources:
            requests: {cpu: 50m, memory: 64Mi}
            limits: {cpu: 500m, memory: 256Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: ["ALL"]}
---
apiVersion: v1
kind: Service
metadata:
  name: demo-discovery
  namespace: default
  labels:
    app.kubernetes.io/name: cnmpc-fleet-discovery
    app.kubernetes.io/instance: demo
    app.kubernetes.io/component: discovery
    app.kubernetes.io/part-of: cnmpc-fleet
spec:
  selector:
    app.kubernetes.io/name: cnmpc-fleet-discovery
    app.kubernetes.io/instance: demo
  ports:
    - {name: discovery, port: 11811, targetPort: discovery, protocol: UDP}
