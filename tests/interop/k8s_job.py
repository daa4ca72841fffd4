"""Reads deploy/montecarlo-job.yaml and deploy/montecarlo-merge.yaml (argv
1 and 2) as Kubernetes would (PyYAML) and
prints, as JSON, what the tests run: the Indexed Job's completions and
its container's shell command, and the merge Job's command. Fails on a
manifest Kubernetes would reject or run differently than documented."""
import json
import sys

import yaml

docs = [d for f in sys.argv[1:3] for d in yaml.safe_load_all(open(f)) if d]
jobs = {d["metadata"]["name"]: d for d in docs if d["kind"] == "Job"}
fly = jobs["hil-montecarlo"]["spec"]
assert fly["completionMode"] == "Indexed", fly
assert fly["parallelism"] <= fly["completions"]
pod = fly["template"]["spec"]
assert pod["restartPolicy"] in ("Never", "OnFailure")
(c,) = pod["containers"]
assert c["command"] == ["sh", "-c"], c["command"]
(cmd,) = c["args"]
assert f"--shards {fly['completions']}" in cmd, (cmd, fly["completions"])
assert "--shard auto" in cmd and "$JOB_COMPLETION_INDEX" in cmd
mounts = {m["name"]: m["mountPath"] for m in c["volumeMounts"]}
volumes = {v["name"] for v in pod["volumes"]}
assert set(mounts) <= volumes, (mounts, volumes)
pvc = [d for d in docs if d["kind"] == "PersistentVolumeClaim"]
assert pvc and "ReadWriteMany" in pvc[0]["spec"]["accessModes"]
merge = jobs["hil-montecarlo-merge"]["spec"]["template"]["spec"]["containers"][0]
print(json.dumps({
    "completions": fly["completions"],
    "command": cmd,
    "merge": merge["args"][0],
    "results": mounts["results"],
}))
