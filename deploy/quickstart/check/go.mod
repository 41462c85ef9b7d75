// Checks deploy/quickstart/kind.yaml against kind's own Go types (strict: an unknown or
// misspelt field fails), without Docker or kind itself: go run . ../kind.yaml
module github.com/cnmpc-fleet/quickstart-check

go 1.25.0

require (
	sigs.k8s.io/kind v0.31.0
	sigs.k8s.io/yaml v1.4.0
)

require github.com/pkg/errors v0.9.1 // indirect
