# The UDP proxy of the example Fleet `demo` (deploy/examples/fleet.yaml): one pod on the
# system node, one UDP port for every agent, the link key from a Secret you create first:
#   python -c "import secrets; print(secrets.token_hex(32))" > link.key
#   kubectl -n default create secret generic demo-link-key --from-file=link.key
#   python -c "import secrets; print(secrets.token_hex(32))" > command.key
#   kubectl -n default create secret generic demo-command-key --from-file=command.key
#   kubectl apply -f deploy/proxy/
apiVersion: apps/v1
kind: Deployment
metadata:
  name: demo-proxy
  namespace: default
  labels:
    app.kubernetes.io/name: cnmpc-fleet-proxy
    app.kubernetes.io/instance: demo
    app.kubernetes.io/component: proxy
    app.kubernetes.io/part-of: cnmpc-fleet
spec:
  replicas: 1  # one proxy per fleet: two would both send commands to the agents
  strategy:
    type: Recreate  # the old pod must free the agents' port before the new one takes it
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-proxy
      app.kubernetes.io/instance: demo
  template:
    metadata:
      labels:
        app.kubernetes.io/name: cnmpc-fleet-proxy
        app.kubernetes.io/instance: demo
        app.kubernetes.io/component: proxy
        app.kubernetes.io/part-of: cnmpc-fleet
    spec:
      nodeSelector:
        cnmpc-fleet.io/role: system
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001  # the emptyDir belongs to this group
      containers:
        - name: proxy
          image: cnmpc-fleet:0.1.0
          args: ["proxy", "--fleet", "demo"]
          env:
            - {name: FLEET_PROXY_LISTEN, value: "0.0.0.0:9000"}
            - {name: FLEET_PROXY_METRICS, value: "0.0.0.0:9100"}
            # The key as hex in the environment: a Secret volume's files are readable by
            # the fsGroup, which the proxy refuses for a key file (udp_proxy/wire/README.md).
            - name: FLEET_LINK_KEY
              valueFrom: {secretKeyRef: {name: demo-link-key, key: link.key}}
            # The command key the controllers sign with (the operator gives it to every
            # CNMPC pod from the same Secret); without it commands are not authenticated.
            - name: FLEET_COMMAND_KEY
              valueFrom:
                secretKeyRef: {name: demo-command-key, key: command.key, optional: true}
            # emptyDir: survives a crash of the container (restartPolicy), not a new pod.
            - {name: FLEET_PROXY_STATE, value: /var/lib/cnmpc-fleet/proxy-state.json}
            # the Fleet's Fast DDS discovery server (deploy/discovery/)
            - {name: ROS_DISCOVERY_SERVER, value: "demo-discovery.default.svc:11811"}
          ports:
            - {name: agents, containerPort: 9000, protocol: UDP}
            - {name: metrics, containerPort: 9100, protocol: TCP}
          livenessProbe:
            httpGet: {path: /healthz, port: metrics}
            periodSeconds: 10
          readinessProbe:
            httpGet: {path: /readyz, port: metrics}
            periodSeconds: 5
          resources:
            requests: {cpu: 500m, memory: 128Mi}
            limits: {cpu: "1", memory: 256Mi}
          volumeMounts:
            - {name: state, mountPath: /var/lib/cnmpc-fleet}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: ["ALL"]}
      volumes:
        - name: state
          emptyDir: {sizeLimit: 1Mi}
