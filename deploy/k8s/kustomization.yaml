# kubectl apply -k deploy/k8s/   (the image: docker build -f deploy/Dockerfile -t rpl-powertrain .
# and push it where the cluster pulls from; set it here with `images:` if it has another name)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: rpl
resources:
  - namespace.yaml
  - configmap.yaml
  - rpl-replay.yaml
  - rpl-learner.yaml
  - rpl-actor.yaml
