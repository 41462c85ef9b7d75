# Helm values for the local cluster (`fleet cluster up`): every pod of the release runs on the
# real node `real-worker`, which is tainted and labelled cnmpc-fleet.io/node=real so that only
# pods asking for it land there (the kwok nodes run no containers).
#   fleet image build
#   fleet cluster exec -- helm install demo charts/cnmpc-fleet -n fleets --create-namespace \
#     -f deploy/local-cluster/values-local.yaml --set fleet.create=true
image:
  pullPolicy: Never  # imported by `fleet image build`; nothing can be pulled here
operator:
  nodeSelector: &real {cnmpc-fleet.io/node: real}
  tolerations: &tolerate
    - {key: cnmpc-fleet.io/node, operator: Equal, value: real, effect: NoSchedule}
  resources:
    requests: {cpu: 50m, memory: 128Mi}
proxy:
  nodeSelector: *real
  tolerations: *tolerate
  resources:
    # Every command and odometry sample crosses the proxy: its request is its CPU weight among
    # the node's pods (cpu.shares), so it gets its turn while new CNMPC pods build their solvers.
    requests: {cpu: 250m, memory: 128Mi}
discovery:
  # No cluster DNS or kube-proxy here: every ROS pod (and the CNMPC pods of the chart's Fleet)
  # reaches the discovery server on the real node's host network at its IP (local_cluster.node).
  host: 10.200.0.10
  nodeSelector: *real
  tolerations: *tolerate
planner:
  nodeSelector: *real
  tolerations: *tolerate
  resources:
    requests: {cpu: 50m, memory: 128Mi}
testHook:
  nodeSelector: *real
  tolerations: *tolerate
fleet:
  spec:
    agents: 4
    pods:
      nodeSelector: cnmpc-fleet.io/node=real
    # Eq. 1-2 sized for the 2-core node: four agents on one CNMPC.
    resources:
      cpuMin: 0.1
      cpuPerAgent: 0.02
      cpuMax: 0.5
      memMin: 192
      memMax: 512
