# The namespace of the rpl-powertrain fleet.
apiVersion: v1
kind: Namespace
metadata:
  name: rpl
  labels:
    app.kubernetes.io/part-of: rpl-powertrain
