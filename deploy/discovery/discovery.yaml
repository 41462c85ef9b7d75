# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand.
# The Fast DDS discovery server of the example Fleet (`fleet discovery-server`); every ROS pod of
# the Fleet sets ROS_DISCOVERY_SERVER to this Service (docs/architecture.md, DDS discovery in a
# cluster).
apiVersion: v1
kind: Service
metadata:
  namespace: fleets
  name: demo-discovery
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-discovery
    app.kubernetes.io/component: discovery
spec:
  selector:
    app.kubernetes.io/name: cnmpc-fleet-discovery
    app.kubernetes.io/instance: demo
  ports:
  - name: discovery
    port: 11811
    targetPort: discovery
    protocol: UDP
---
apiVersion: apps/v1
kind: Deployment
metadata:
  namespace: fleets
  name: demo-discovery
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-discovery
    app.kubernetes.io/component: discovery
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-discovery
      app.kubernetes.io/instance: demo
  template:
    metadata:
      labels:
        app.kubernetes.io/part-of: cnmpc-fleet
        app.kubernetes.io/instance: demo
        app.kubernetes.io/managed-by: Helm
        helm.sh/chart: cnmpc-fleet-0.1.0
        app.kubernetes.io/name: cnmpc-fleet-discovery
        app.kubernetes.io/component: discovery
    spec:
      hostNetwork: true
      dnsPolicy: ClusterFirstWithHostNet
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
      - name: discovery
        image: cnmpc-fleet:0.1.0
        imagePullPolicy: IfNotPresent
        args:
        - discovery-server
        - --listen
        - 0.0.0.0:11811
        ports:
        - name: discovery
          containerPort: 11811
          protocol: UDP
        resources:
          limits:
            cpu: 500m
            memory: 256Mi
          requests:
            cpu: 50m
            memory: 64Mi
        securityContext:
          allowPrivilegeEscalation: false
          readOnlyRootFilesystem: true
          capabilities:
            drop:
            - ALL
