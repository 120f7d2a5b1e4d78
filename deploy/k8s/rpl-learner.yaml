# The learner: one StatefulSet pod with a persistent volume for its out_dir (checkpoint/,
# restored on restart, and policy_versions/), the ClusterIP Service the actors watch
# (rpl-learner:50052), rpl-policy-api, the PolicyService for vehicles outside the cluster, and
# the headless Service rpl-learner-pods that governs the StatefulSet.
apiVersion: v1
kind: Service
metadata:
  name: rpl-learner
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-learner
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: rpl-learner
  ports:
    - name: policy
      port: 50052
      targetPort: policy
      protocol: TCP
    - name: metrics
      port: 9464
      targetPort: metrics
      protocol: TCP
---
# The vehicles' endpoint: the PolicyService (gRPC, mutual TLS) behind a load balancer. The
# server certificate has to name the address vehicles dial (`rpl certs --dns/--ip`, or
# RPL_DNS / RPL_IPS of compose/pki.sh).
apiVersion: v1
kind: Service
metadata:
  name: rpl-policy-api
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-learner
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  type: LoadBalancer
  selector:
    app.kubernetes.io/name: rpl-learner
  ports:
    - name: policy
      port: 50052
      targetPort: policy
      protocol: TCP
---
# The StatefulSet's governing Service (headless): the pod's stable DNS name
# rpl-learner-0.rpl-learner-pods.
apiVersion: v1
kind: Service
metadata:
  name: rpl-learner-pods
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-learner
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: rpl-learner
  ports:
    - name: policy
      port: 50052
      protocol: TCP
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: rpl-learner
  namespace: rpl
  labels:
    app.kubernetes.io/name: rpl-learner
    app.kubernetes.io/part-of: rpl-powertrain
spec:
  serviceName: rpl-learner-pods
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: rpl-learner
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rpl-learner
        app.kubernetes.io/part-of: rpl-powertrain
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM: the update in progress finishes and a checkpoint is written.
      terminationGracePeriodSeconds: 120
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      initContainers:
        # A Secret volume's files are group-readable under fsGroup, which the learner refuses
        # for a private key: copy the signing key into memory with mode 0600.
        - name: signing-key
          image: rpl-powertrain:latest
          imagePullPolicy: IfNotPresent
          command: ["sh", "-c", "cp /var/run/rpl/signing-key/policy_signing_key.pem /var/lib/rpl/signing/ && chmod 600 /var/lib/rpl/signing/policy_signing_key.pem"]
          volumeMounts:
            - name: signing-key-secret
              mountPath: /var/run/rpl/signing-key
              readOnly: true
            - name: signing-key
              mountPath: /var/lib/rpl/signing
      containers:
        - name: rpl-learner
          image: rpl-powertrain:latest
          imagePullPolicy: IfNotPresent
          command: ["rpl-learner", "--config", "/etc/rpl/learner.yaml"]
          env:
            - name: CYCLONEDDS_URI
              value: file:///etc/rpl/cyclonedds.xml
          ports:
            - name: policy
              containerPort: 50052
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          # The kubelet's own gRPC probe cannot present a client certificate: `rpl health` over
          # mutual TLS with the operator certificate.
          readinessProbe:
            exec:
              command: ["rpl", "health", "--grpc", "127.0.0.1:50052", "--tls-ca",
                        "/var/lib/rpl/tls/ca.crt", "--tls-cert", "/var/lib/rpl/tls/operator.crt",
                        "--tls-key", "/var/lib/rpl/tls/operator.key"]
            periodSeconds: 10
            timeoutSeconds: 5
          livenessProbe:
            httpGet:
              path: /metrics
              port: metrics
            initialDelaySeconds: 60
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
          volumeMounts:
            - name: config
              mountPath: /etc/rpl
              readOnly: true
            - name: data
              mountPath: /var/lib/rpl/learner
            - name: tls
              mountPath: /var/lib/rpl/tls
              readOnly: true
            - name: signing-key
              mountPath: /var/lib/rpl/signing
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: rpl-config
        # ca.crt, server.*, learner.*, operator.* (kustomization.yaml's secretGenerator).
        - name: tls
          secret:
            secretName: rpl-tls-servers
            defaultMode: 0440
        - name: signing-key-secret
          secret:
            secretName: rpl-signing-key
            defaultMode: 0440
        - name: signing-key
          emptyDir:
            medium: Memory
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 5Gi
