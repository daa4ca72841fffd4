# A Monte Carlo campaign as a Kubernetes Indexed Job: one pod per shard,
# each flying the run indices i with i mod 10 = JOB_COMPLETION_INDEX
# (`hil montecarlo --shard auto` reads it; the shard count is the Job's
# completions, passed as --shards), each writing its own directory on a
# shared volume. When every index has succeeded, deploy/montecarlo-merge.yaml
# merges the shards into /results/merged (runs.jsonl, summary.json,
# report.md).
#
#   kubectl create configmap hil-campaigns --from-file=campaigns/
#   kubectl apply -f deploy/montecarlo-job.yaml
#   kubectl wait --for=condition=complete --timeout=2h job/hil-montecarlo
#   kubectl apply -f deploy/montecarlo-merge.yaml
#
# The image holds the `hil` binary on its PATH (see README, "Campaigns on a
# cluster"). A pod that is killed mid-campaign resumes its shard when it
# is retried: runs already in its runs.jsonl are skipped.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: hil-results
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 2Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: hil-montecarlo
  labels:
    app: hil-montecarlo
    step: fly
spec:
  completionMode: Indexed
  completions: 10
  parallelism: 10
  backoffLimitPerIndex: 2
  template:
    metadata:
      labels:
        app: hil-montecarlo
    spec:
      restartPolicy: Never
      containers:
        - name: montecarlo
          image: hil-gateway:latest
          command: ["sh", "-c"]
          args:
            - exec hil montecarlo --campaign /campaigns/robustness.toml --shard auto --shards 10 --jobs 2 --out /results/shard-$JOB_COMPLETION_INDEX
          resources:
            requests: {cpu: "2", memory: 128Mi}
            limits: {memory: 512Mi}
          volumeMounts:
            - {name: results, mountPath: /results}
            - {name: campaigns, mountPath: /campaigns, readOnly: true}
      volumes:
        - name: results
          persistentVolumeClaim: {claimName: hil-results}
        - name: campaigns
          configMap: {name: hil-campaigns}
