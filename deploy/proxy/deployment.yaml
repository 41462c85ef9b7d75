# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand.
# The UDP proxy of the example Fleet; the link key and the command key (the controllers sign with
# it) come from Secrets you create first:
#   python -c "import secrets; print(secrets.token_hex(32))" > link.key
#   kubectl -n fleets create secret generic demo-link-key --from-file=link.key
#   python -c "import secrets; print(secrets.token_hex(32))" > command.key
#   kubectl -n fleets create secret generic demo-command-key --from-file=command.key
apiVersion: apps/v1
kind: Deployment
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
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-proxy
      app.kubernetes.io/instance: demo
  template:
    metadata:
      labels:
        app.kubernetes.io/part-of: cnmpc-fleet
        app.kubernetes.io/instance: demo
        app.kubernetes.io/managed-by: Helm
        helm.sh/chart: cnmpc-fleet-0.1.0
        app.kubernetes.io/name: cnmpc-fleet-proxy
        app.kubernetes.io/component: proxy
    spec:
      hostNetwork: true
      dnsPolicy: ClusterFirstWithHostNet
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
      - name: proxy
        image: cnmpc-fleet:0.1.0
        imagePullPolicy: IfNotPresent
        args:
        - proxy
        - --fleet=demo
        - --failsafe-hold-after=0.5
        - --failsafe-land-after=3
        - --failsafe-descent-rate=0.5
        - --failsafe-max-command-age=0.3
        - --instance-failover=0.15
        env:
        - name: FLEET_PROXY_LISTEN
          value: 0.0.0.0:9000
        - name: FLEET_PROXY_METRICS
          value: 0.0.0.0:9100
        - name: FLEET_LINK_KEY
          valueFrom:
            secretKeyRef:
              name: demo-link-key
              key: link.key
        - name: FLEET_COMMAND_KEY
          valueFrom:
            secretKeyRef:
              name: demo-command-key
              key: command.key
        - name: FLEET_PROXY_STATE
          value: /var/lib/cnmpc-fleet/proxy-state.json
        - name: FLEET_PROXY_WORKERS
          value: '1'
        - name: ROS_DISCOVERY_SERVER
          value: demo-discovery.fleets.svc:11811
        - name: FASTDDS_BUILTIN_TRANSPORTS
          value: UDPv4
        ports:
        - name: agents
          containerPort: 9000
          protocol: UDP
        - name: metrics
          containerPort: 9100
          protocol: TCP
        livenessProbe:
          httpGet:
            path: /healthz
            port: metrics
          periodSeconds: 10
        readinessProbe:
          httpGet:
            path: /readyz
            port: metrics
          periodSeconds: 5
        resources:
          limits:
            cpu: '1'
            memory: 256Mi
          requests:
            cpu: 500m
            memory: 128Mi
        volumeMounts:
        - name: tmp
          mountPath: /tmp
        - name: state
          mountPath: /var/lib/cnmpc-fleet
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
      - name: state
        emptyDir:
          sizeLimit: 1Mi
