# Evaluates the training run's best checkpoint over 100 episodes spread over
# every env-server replica; the report (episodes.jsonl, summary.json,
# summary.md) lands in the run directory, and a mean below --min-return fails
# the Job.
#   kubectl apply -f docker/k8s/eval-job.yaml
#   kubectl logs -f job/agent-eval
apiVersion: batch/v1
kind: Job
metadata:
  name: agent-eval
spec:
  backoffLimit: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: agent-eval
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
            - eval
            - --checkpoint=/runs/cartpole-bt-dqn
            - --episodes=100
            - --report=/runs/cartpole-bt-dqn/eval
            - --min-return=400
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
