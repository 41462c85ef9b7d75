// The pod sandbox ("pause") program of the local cluster's real node: registry.k8s.io
// cannot be reached here, so build.sh compiles this into a static binary and the cluster
// packs it into a one-file image that containerd uses as its sandbox_image.
module github.com/cnmpc-fleet/local-cluster/pause

go 1.25.0
