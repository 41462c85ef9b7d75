# `helm test <release>`: a pod that checks that the operator and the proxy answer /healthz
# (local_cluster/helm_check.py). Its ServiceAccount may list pods in the namespace only;
# everything here is a test hook, deleted once it passed (nothing outlives `helm uninstall`).
{{- $name := printf "%s-test" .Release.Name }}
{{- $hook := dict "helm.sh/hook" "test" "helm.sh/hook-delete-policy" "before-hook-creation,hook-succeeded" }}
apiVersion: v1
kind: ServiceAccount
metadata:
  name: {{ $name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
  annotations:
    {{- toYaml $hook | nindent 4 }}
    helm.sh/hook-weight: "-2"
---
apiVersion: rbac.authorization.k8s.io/v1
kind: Role
metadata:
  name: {{ $name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
  annotations:
    {{- toYaml $hook | nindent 4 }}
    helm.sh/hook-weight: "-2"
rules:
  - apiGroups: [""]
    resources: ["pods"]
    verbs: ["list"]  # find the operator's and the proxy's pods and their IPs
---
apiVersion: rbac.authorization.k8s.io/v1
kind: RoleBinding
metadata:
  name: {{ $name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
  annotations:
    {{- toYaml $hook | nindent 4 }}
    helm.sh/hook-weight: "-1"
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: Role
  name: {{ $name }}
subjects:
  - kind: ServiceAccount
    name: {{ $name }}
    namespace: {{ .Release.Namespace }}
---
apiVersion: v1
kind: Pod
metadata:
  name: {{ $name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/component: test
  annotations:
    {{- toYaml $hook | nindent 4 }}
spec:
  serviceAccountName: {{ $name }}
  restartPolicy: Never
  {{- include "cnmpc-fleet.podPlacement" .Values.testHook | nindent 2 }}
  {{- include "cnmpc-fleet.podNetwork" . | nindent 2 }}
  securityContext:
    runAsNonRoot: true
    runAsUser: 10001
  containers:
    - name: health
      image: {{ include "cnmpc-fleet.image" . }}
      imagePullPolicy: {{ .Values.image.pullPolicy }}
      command: ["python", "-m", "local_cluster.helm_check"]
      args: ["--namespace", {{ .Release.Namespace | quote }}, "--release", {{ .Release.Name | quote }}]
      resources:
        requests: {cpu: 50m, memory: 64Mi}
        limits: {cpu: 500m, memory: 256Mi}
      volumeMounts:
        - {name: tmp, mountPath: /tmp}
      securityContext:
        {{- include "cnmpc-fleet.containerSecurity" . | nindent 8 }}
  volumes:
    - name: tmp
      emptyDir: {sizeLimit: 16Mi}
