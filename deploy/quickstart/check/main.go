// Command check decodes a kind cluster config into kind's v1alpha4 Cluster type strictly.
package main

import (
	"fmt"
	"os"

	"sigs.k8s.io/kind/pkg/apis/config/v1alpha4"
	"sigs.k8s.io/yaml"
)

func main() {
	if len(os.Args) != 2 {
		fmt.Fprintln(os.Stderr, "usage: check KIND_CONFIG.yaml")
		os.Exit(2)
	}
	data, err := os.ReadFile(os.Args[1])
	if err != nil {
		fmt.Fprintln(os.Stderr, err)
		os.Exit(1)
	}
	var cluster v1alpha4.Cluster
	if err := yaml.UnmarshalStrict(data, &cluster); err != nil {
		fmt.Fprintf(os.Stderr, "%s: %v\n", os.Args[1], err)
		os.Exit(1)
	}
	if cluster.Kind != "Cluster" || cluster.APIVersion != "kind.x-k8s.io/v1alpha4" {
		fmt.Fprintf(os.Stderr, "%s: kind/apiVersion %q/%q\n", os.Args[1], cluster.Kind, cluster.APIVersion)
		os.Exit(1)
	}
	for _, node := range cluster.Nodes {
		for _, mapping := range node.ExtraPortMappings {
			fmt.Printf("%s node: %s:%d -> %d/%s\n", node.Role, mapping.ListenAddress,
				mapping.HostPort, mapping.ContainerPort, mapping.Protocol)
		}
	}
	fmt.Printf("%s: valid kind %s %s\n", os.Args[1], cluster.APIVersion, cluster.Kind)
}
