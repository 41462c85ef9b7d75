{{- if .Values.proxy.enabled }}
{{- if not .Values.proxy.linkKeySecret }}
{{- $secret := include "cnmpc-fleet.linkKeySecret" . }}
{{- $existing := lookup "v1" "Secret" .Release.Namespace $secret }}
apiVersion: v1
kind: Secret
metadata:
  name: {{ $secret }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-proxy
    app.kubernetes.io/component: proxy
type: Opaque
data:
  # 32 random bytes as 64 hex digits (the SHA-256 of 32 random bytes), drawn once and kept
  # on upgrades (the robots hold a copy); passes the proxy's key checks.
  link.key: {{ if $existing }}{{ index $existing.data "link.key" }}{{ else }}{{ randBytes 32 | sha256sum | b64enc }}{{ end }}
---
{{- end }}
{{- $commandSecret := printf "%s-command-key" .Values.fleet.name }}
{{- if .Values.proxy.createCommandKey }}
{{- $existingCommand := lookup "v1" "Secret" .Release.Namespace $commandSecret }}
apiVersion: v1
kind: Secret
metadata:
  name: {{ $commandSecret }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/component: proxy
type: Opaque
data:
  # The controllers sign their commands with it (the operator mounts it into every CNMPC pod
  # as $FLEET_COMMAND_KEY); the proxy forwards only commands it verifies.
  command.key: {{ if $existingCommand }}{{ index $existingCommand.data "command.key" }}{{ else }}{{ randBytes 32 | sha256sum | b64enc }}{{ end }}
---
{{- end }}
# The proxy of fleet {{ .Values.fleet.name }} (same settings as deploy/proxy/, udp_proxy/README.md).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ include "cnmpc-fleet.proxyName" . }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-proxy
    app.kubernetes.io/component: proxy
spec:
  replicas: 1  # one proxy per fleet: two would both send commands to the agents
  strategy:
    type: Recreate  # the old pod must free the agents' port before the new one takes it
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-proxy
      app.kubernetes.io/instance: {{ .Release.Name }}
  template:
    metadata:
      labels:
        {{- include "cnmpc-fleet.labels" . | nindent 8 }}
        app.kubernetes.io/name: cnmpc-fleet-proxy
        app.kubernetes.io/component: proxy
    spec:
      {{- include "cnmpc-fleet.podPlacement" .Values.proxy | nindent 6 }}
      {{- include "cnmpc-fleet.podNetwork" $ | nindent 6 }}
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001  # the emptyDir belongs to this group
      {{- $standby := and .Values.proxy.standby (eq (int .Values.proxy.workers) 1) }}
      containers:
      {{- range $role := ternary (list "proxy" "standby") (list "proxy") $standby }}
      {{- $metrics := ternary 9101 9100 (eq $role "standby") }}
      {{- $port := ternary "standby-metrics" "metrics" (eq $role "standby") }}
        - name: {{ $role }}
          image: {{ include "cnmpc-fleet.image" $ }}
          imagePullPolicy: {{ $.Values.image.pullPolicy }}
          {{- $failsafe := $.Values.fleet.spec.failsafe }}
          # The Fleet's spec.failsafe: the proxy sends it to every agent (failsafe frames).
          args:
            - proxy
            - --fleet={{ $.Values.fleet.name }}
            - --failsafe-hold-after={{ $failsafe.holdAfter }}
            - --failsafe-land-after={{ $failsafe.landAfter }}
            - --failsafe-descent-rate={{ $failsafe.descentRate }}
            - --failsafe-max-command-age={{ $failsafe.maxCommandAge }}
            # spec.replicas > 1: a silent controller instance is replaced after 1.5 periods
            - --instance-failover={{ mulf 1.5 $.Values.fleet.spec.nmpc.samplingTime }}
            {{- if eq $role "standby" }}
            # waits warm while the proxy container holds the port, takes it when that dies
            - --standby
            {{- end }}
          env:
            - {name: FLEET_PROXY_LISTEN, value: "0.0.0.0:9000"}
            - {name: FLEET_PROXY_METRICS, value: "0.0.0.0:{{ $metrics }}"}
            # hex in the environment: a Secret volume's files are readable by the fsGroup,
            # which the proxy refuses for a key file
            - name: FLEET_LINK_KEY
              valueFrom:
                secretKeyRef: {name: {{ include "cnmpc-fleet.linkKeySecret" $ }}, key: link.key}
            - name: FLEET_COMMAND_KEY
              valueFrom:
                secretKeyRef: {name: {{ $commandSecret }}, key: command.key}
            - {name: FLEET_PROXY_STATE, value: /var/lib/cnmpc-fleet/proxy-state.json}
            - {name: FLEET_PROXY_WORKERS, value: {{ $.Values.proxy.workers | quote }}}
            {{- include "cnmpc-fleet.discoveryEnv" $ | nindent 12 }}
          ports:
            {{- if eq $role "proxy" }}
            - {name: agents, containerPort: 9000, protocol: UDP}
            {{- end }}
            - {name: {{ $port }}, containerPort: {{ $metrics }}, protocol: TCP}
          livenessProbe:
            httpGet: {path: /healthz, port: {{ $port }}}
            periodSeconds: 10
          readinessProbe:
            httpGet: {path: /readyz, port: {{ $port }}}
            periodSeconds: 5
          resources:
            {{- toYaml $.Values.proxy.resources | nindent 12 }}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}  # HOME, ROS_HOME: the root filesystem is read-only
            - {name: state, mountPath: /var/lib/cnmpc-fleet}
          securityContext:
            {{- include "cnmpc-fleet.containerSecurity" $ | nindent 12 }}
      {{- end }}
      volumes:
        - name: tmp
          emptyDir: {sizeLimit: 64Mi}
        - name: state
          emptyDir: {sizeLimit: 1Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: {{ include "cnmpc-fleet.proxyName" . }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-proxy
    app.kubernetes.io/component: proxy
spec:
  type: NodePort
  externalTrafficPolicy: Local  # keep the agent's own source address (NAT-free replies)
  selector:
    app.kubernetes.io/name: cnmpc-fleet-proxy
    app.kubernetes.io/instance: {{ .Release.Name }}
  ports:
    - {name: agents, port: 9000, targetPort: agents, protocol: UDP, nodePort: {{ .Values.proxy.nodePort }}}
    - {name: metrics, port: 9100, targetPort: metrics, protocol: TCP}
{{- end }}
