# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand.
# The operator, one pod on the system node. The Fleet CRD must exist first: `kubectl apply -f
# deploy/crds/`.
apiVersion: apps/v1
kind: Deployment
metadata:
  namespace: fleets
  name: demo-operator
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/component: operator
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-operator
      app.kubernetes.io/instance: demo
  template:
    metadata:
      labels:
        app.kubernetes.io/part-of: cnmpc-fleet
        app.kubernetes.io/instance: demo
        app.kubernetes.io/managed-by: Helm
        helm.sh/chart: cnmpc-fleet-0.1.0
        app.kubernetes.io/name: cnmpc-fleet-operator
        app.kubernetes.io/component: operator
    spec:
      serviceAccountName: demo-operator
      hostNetwork: true
      dnsPolicy: ClusterFirstWithHostNet
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
      - name: operator
        image: cnmpc-fleet:0.1.0
        imagePullPolicy: IfNotPresent
        args:
        - operator
        - --health
        - 0.0.0.0:17900
        - --metrics
        - 0.0.0.0:9090
        ports:
        - name: health
          containerPort: 17900
        - name: http-metrics
          containerPort: 9090
        readinessProbe:
          httpGet:
            path: /healthz
            port: health
          periodSeconds: 5
        livenessProbe:
          httpGet:
            path: /healthz
            port: health
          initialDelaySeconds: 30
          periodSeconds: 10
          failureThreshold: 6
        env:
        - name: ROS_DISCOVERY_SERVER
          value: demo-discovery.fleets.svc:11811
        - name: FASTDDS_BUILTIN_TRANSPORTS
          value: UDPv4
        resources:
          limits:
            cpu: 500m
            memory: 256Mi
          requests:
            cpu: 100m
            memory: 128Mi
        volumeMounts:
        - name: tmp
          mountPath: /tmp
        securityContext:
          allowPrivilegeEscalation: false
          readOnlyRootFilesystem: true
          capabilities:
            drop:
            - ALL
      volumes:
      - name: tmp
        emptyDir:
          sizeLimit: 64Mi
