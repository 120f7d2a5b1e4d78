# RPL=build/cli/rpl sh deploy/compose/pki.sh deploy/k8s/pki   (once: the fleet's dev CA,
#   certificates and policy signing key; or a real PKI's files under these names)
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
# The PKI as Secrets, from the files of deploy/k8s/pki/ (never committed: .gitignore). The CA
# key stays out of the cluster; the signing key goes to the learner only, each actor pod copies
# only its own pair (rpl-actor.yaml).
secretGenerator:
  - name: rpl-tls-servers
    files:
      - pki/ca.crt
      - pki/server.crt
      - pki/server.key
      - pki/learner.crt
      - pki/learner.key
      - pki/operator.crt
      - pki/operator.key
  - name: rpl-signing-key
    files:
      - pki/policy_signing_key.pem
  - name: rpl-tls-actors
    files:
      - pki/ca.crt
      - pki/policy_signing_key.pub.pem
      - pki/actor-rpl-actor-0.crt
      - pki/actor-rpl-actor-0.key
      - pki/actor-rpl-actor-1.crt
      - pki/actor-rpl-actor-1.key
      - pki/actor-rpl-actor-2.crt
      - pki/actor-rpl-actor-2.key
