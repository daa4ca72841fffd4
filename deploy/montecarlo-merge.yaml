# Merges the shards of deploy/montecarlo-job.yaml once every index has
# succeeded: the same campaign in each shard, no run twice with different
# results; writes /results/merged/{runs.jsonl,summary.json,report.md}.
#
#   kubectl apply -f deploy/montecarlo-merge.yaml
#   kubectl logs job/hil-montecarlo-merge       # the claims, held or not
apiVersion: batch/v1
kind: Job
metadata:
  name: hil-montecarlo-merge
  labels:
    app: hil-montecarlo
    step: merge
spec:
  completions: 1
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: hil-gateway:latest
          command: ["sh", "-c"]
          args:
            - exec hil montecarlo merge /results/shard-* --out /results/merged
          resources:
            requests: {cpu: "1", memory: 128Mi}
            limits: {memory: 512Mi}
          volumeMounts:
            - {name: results, mountPath: /results}
      volumes:
        - name: results
          persistentVolumeClaim: {claimName: hil-results}
