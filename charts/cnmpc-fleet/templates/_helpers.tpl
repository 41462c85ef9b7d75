{{/* Labels every object of the chart carries (app.kubernetes.io/*). */}}
{{- define "cnmpc-fleet.labels" -}}
app.kubernetes.io/part-of: cnmpc-fleet
app.kubernetes.io/instance: {{ .Release.Name }}
app.kubernetes.io/managed-by: {{ .Release.Service }}
helm.sh/chart: {{ printf "%s-%s" .Chart.Name .Chart.Version }}
{{- end -}}

{{- define "cnmpc-fleet.image" -}}
{{ .Values.image.repository }}:{{ .Values.image.tag }}
{{- end -}}

{{- define "cnmpc-fleet.operatorName" -}}
{{ .Release.Name }}-operator
{{- end -}}

{{- define "cnmpc-fleet.proxyName" -}}
{{ .Release.Name }}-proxy
{{- end -}}

{{- define "cnmpc-fleet.linkKeySecret" -}}
{{ .Values.proxy.linkKeySecret | default (printf "%s-link-key" .Release.Name) }}
{{- end -}}

{{/* The pod security settings of every container of the chart. */}}
{{- define "cnmpc-fleet.containerSecurity" -}}
allowPrivilegeEscalation: false
readOnlyRootFilesystem: true
capabilities: {drop: ["ALL"]}
{{- end -}}

{{/* A value as JSON, a decimal string made a number: `helm --set` keeps 0.3 a string
(values.schema.json lets such strings through for number fields only). */}}
{{- define "cnmpc-fleet.json" -}}
{{- if and (kindIs "string" .) (regexMatch "^[-+]?([0-9]+\\.?[0-9]*|\\.[0-9]+)([eE][-+]?[0-9]+)?$" .) -}}
{{- float64 . | toJson -}}
{{- else -}}
{{- toJson . -}}
{{- end -}}
{{- end -}}

{{/* A copy of a values map (the Fleet spec) with every decimal string made a number. */}}
{{- define "cnmpc-fleet.typed" -}}
{{- $out := dict -}}
{{- range $key, $value := . -}}
{{- if kindIs "map" $value -}}
{{- $_ := set $out $key (include "cnmpc-fleet.typed" $value | fromYaml) -}}
{{- else if kindIs "slice" $value -}}
{{- $parts := list -}}
{{- range $value }}{{ $parts = append $parts (include "cnmpc-fleet.json" .) }}{{ end -}}
{{- $_ := set $out $key (printf "[%s]" (join "," $parts) | fromJsonArray) -}}
{{- else -}}
{{- $_ := set $out $key (printf "[%s]" (include "cnmpc-fleet.json" $value) | fromJsonArray | first) -}}
{{- end -}}
{{- end -}}
{{- toYaml $out -}}
{{- end -}}

{{/*
nodeSelector and tolerations of one component (its values section), each only when set.
*/}}
{{- define "cnmpc-fleet.podPlacement" -}}
{{- with .nodeSelector }}
nodeSelector:
  {{- toYaml . | nindent 2 }}
{{- end }}
{{- with .tolerations }}
tolerations:
  {{- toYaml . | nindent 2 }}
{{- end }}
{{- end }}

{{/*
The node's network for the system pods when .Values.hostNetwork (docs/architecture.md).
*/}}
{{- define "cnmpc-fleet.podNetwork" -}}
{{- if .Values.hostNetwork }}
hostNetwork: true
dnsPolicy: ClusterFirstWithHostNet
{{- end }}
{{- end }}

{{/* The address of the Fleet's discovery server, HOST:PORT: discovery.host, or the discovery
Service's name when that is empty. The one place every ROS pod's discovery comes from. */}}
{{- define "cnmpc-fleet.discoveryServer" -}}
{{- $service := printf "%s-discovery.%s.svc" .Values.fleet.name .Release.Namespace -}}
{{- printf "%s:%d" (.Values.discovery.host | default $service) (int .Values.discovery.port) -}}
{{- end -}}

{{/* ROS_DISCOVERY_SERVER of every ROS pod of the release (an env list item: the proxy, the
planner, the operator's adaptive loop), when the chart runs the Fleet's discovery server. */}}
{{- define "cnmpc-fleet.discoveryEnv" -}}
{{- if .Values.discovery.enabled }}
- name: ROS_DISCOVERY_SERVER
  value: {{ include "cnmpc-fleet.discoveryServer" . | quote }}
- name: FASTDDS_BUILTIN_TRANSPORTS  # UDP only: each pod has its own /dev/shm (contracts.py)
  value: UDPv4
{{- end }}
{{- end }}
