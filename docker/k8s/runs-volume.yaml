# The run directories (config, metrics, checkpoints), shared by training and
# evaluation.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: agent-runs
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 5Gi
