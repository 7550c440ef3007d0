# BT DQN on CartPole-v1 against every env-server replica (env-server.yaml).
#   kubectl apply -f docker/k8s/runs-volume.yaml -f docker/k8s/train-job.yaml
#   kubectl logs -f job/agent-train
apiVersion: batch/v1
kind: Job
metadata:
  name: agent-train
spec:
  backoffLimit: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: agent-train
    spec:
      restartPolicy: Never
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: agent
          image: bt-agent:latest
          imagePullPolicy: IfNotPresent
          args:
            - train
            - --algo=bt-dqn
            - --env=CartPole-v1
            - --steps=50000
            - --actors=4
            - --run-dir=/runs/cartpole-bt-dqn
            - --env-url=http://env-server:8000
          env:
            - name: ENV_SERVER_TOKEN_FILE
              value: /run/secrets/env-server/token
          volumeMounts:
            - name: runs
              mountPath: /runs
            - name: token
              mountPath: /run/secrets/env-server
              readOnly: true
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
      volumes:
        - name: runs
          persistentVolumeClaim:
            claimName: agent-runs
        - name: token
          secret:
            secretName: env-server-token
