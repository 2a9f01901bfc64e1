# A sharded adaptmc campaign as a Kubernetes Indexed Job: one pod a shard, all writing one run
# directory on a shared volume.
#
# Each pod runs `adaptmc run /campaigns/smoke.toml --out /results/smoke-1 --quiet --resume`.
# Kubernetes sets JOB_COMPLETION_INDEX (0..completions-1) in each pod of an Indexed Job; adaptmc
# flies shard JOB_COMPLETION_INDEX of ADAPTMC_SHARD_COUNT, so ADAPTMC_SHARD_COUNT below must equal
# `completions`. The last shard to finish merges the run (summary.parquet, comparisons.parquet).
# --resume makes a retried pod (backoffLimit) finish its shard instead of failing on the files
# the failed attempt left; it checks that the campaign, seed and samples are the run's.
#
# What to change:
#   - image: an image with the adaptmc binary on its PATH (built from this repository);
#   - the campaign: the ConfigMap below holds campaigns/smoke.toml; to use the repository's files
#     instead, delete that document and run
#         kubectl create configmap adaptmc-campaigns --from-file=campaigns/
#     then name the file in the container's args;
#   - the run directory (/results/smoke-1): a new one for each run, since a finished run cannot be
#     flown into again (delete the Job before applying it anew: its spec cannot be changed);
#   - completions, parallelism and ADAPTMC_SHARD_COUNT (keep completions = ADAPTMC_SHARD_COUNT);
#   - extra run arguments (--samples N, --seed S), the same for every shard, after --resume;
#   - storageClassName: one that offers ReadWriteMany (NFS, CephFS, EFS, Azure Files, ...), since
#     every pod writes the same directory at once; resources to fit the nodes.
#
# Run it, wait for it, and look at the run:
#     kubectl apply -f scripts/k8s/indexed-job.yaml
#     kubectl wait --for=condition=complete job/adaptmc-smoke --timeout=2h
#     kubectl logs -l job-name=adaptmc-smoke --prefix
#
# The last shard merged; to check, merge again (harmless) and gate, run adaptmc in a pod that
# mounts the same volume, e.g. the Job at the end of this file (commented out, since it has to
# wait for this one): `adaptmc status DIR` (exit 0 complete, 1 incomplete, 2 damaged),
# `adaptmc merge DIR`, then `adaptmc gate DIR --junit DIR/gate.xml` (exit 0 all pass, 1 a rule
# fails or is inconclusive, 2 on error, which includes a campaign without [[gate]] rules and a
# `no_regression_vs` rule without --baseline DIR: smoke.toml's third rule needs one).
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: adaptmc-results
spec:
  accessModes: ["ReadWriteMany"]
  # storageClassName: nfs-client   # CHANGE: a class that offers ReadWriteMany
  resources:
    requests:
      storage: 10Gi
---
apiVersion: v1
kind: ConfigMap
metadata:
  name: adaptmc-campaigns
data:
  # A copy of campaigns/smoke.toml (see there for what it means).
  smoke.toml: |
    [campaign]
    name = "smoke"
    samples = 50
    seed = 20261214
    sampler = "sobol"
    confidence = 0.95
    nightly = true

    [sim]
    duration_s = 20.0
    dt_s = 0.001
    integrator = "rk4"

    [plant]
    preset = "gtm-pitch"

    [[controller]]
    name = "none"
    preset = "none"

    [[controller]]
    name = "mrac"
    preset = "mrac"

    [[controller]]
    name = "ocm"
    preset = "ocm"

    [[controller]]
    name = "ocm-cov"
    preset = "ocm-cov"

    [[controller]]
    name = "ocm-cov-beta0.5"
    preset = "ocm-cov-beta0.5"

    [[controller]]
    name = "ocm-norm"
    preset = "ocm-norm"

    [dispersion]
    theta_star_scale = { dist = "uniform", low = 0.5, high = 1.5 }
    delay_ms = { dist = "uniform", low = 0.0, high = 120.0 }
    step_rad = { dist = "uniform", low = 0.02, high = 0.15 }

    [command]
    kind = "step"

    [failure]
    require_bounded = true
    max_abs_theta_error_rad = 0.05

    [[gate]]
    name = "covariance law: failure rate below 5 % at 90 %"
    controller = "ocm-cov"
    metric = "failure_rate"
    max = 0.05
    confidence = 0.9

    [[gate]]
    name = "normalization: failure rate below 5 % at 90 %"
    controller = "ocm-norm"
    metric = "failure_rate"
    max = 0.05
    confidence = 0.9

    [[gate]]
    name = "no controller fails more often than in the baseline run"
    metric = "failure_rate"
    no_regression_vs = "baseline"
---
apiVersion: batch/v1
kind: Job
metadata:
  name: adaptmc-smoke
  labels:
    app.kubernetes.io/name: adaptmc
spec:
  completionMode: Indexed
  completions: 4            # CHANGE: the number of shards; = ADAPTMC_SHARD_COUNT below
  parallelism: 4            # how many shards fly at once (<= completions)
  backoffLimit: 6           # pod retries, over all the shards
  ttlSecondsAfterFinished: 604800   # the Job object goes after a week; the results stay on the volume
  template:
    metadata:
      labels:
        app.kubernetes.io/name: adaptmc
    spec:
      restartPolicy: Never
      containers:
        - name: adaptmc
          image: registry.example.com/adaptmc:latest   # CHANGE: an image with adaptmc on its PATH
          command: ["adaptmc"]
          args:
            - run
            - /campaigns/smoke.toml   # CHANGE: the campaign file, a key of the ConfigMap
            - --out
            - /results/smoke-1        # CHANGE: a new run directory for each run
            - --quiet
            - --resume
            # - --samples
            # - "400"
          env:
            - name: ADAPTMC_SHARD_COUNT
              value: "4"              # CHANGE: must equal spec.completions
            # JOB_COMPLETION_INDEX, the shard index, is set by Kubernetes.
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              memory: 2Gi
          volumeMounts:
            - name: campaigns
              mountPath: /campaigns
              readOnly: true
            - name: results
              mountPath: /results
      volumes:
        - name: campaigns
          configMap:
            name: adaptmc-campaigns
        - name: results
          persistentVolumeClaim:
            claimName: adaptmc-results
#
# After the Job above has completed: merge (again) and gate, in a pod on the same volume.
# Uncomment, then `kubectl apply -f` this file again (the documents above are unchanged) and
# `kubectl logs job/adaptmc-smoke-gate`; the Job fails when the gate does not pass, and the JUnit
# file is /results/smoke-1/gate.xml on the volume. Add "--baseline", "/results/<earlier run>"
# after the gate's --junit for smoke.toml's no_regression_vs rule, or drop the gate line for a
# campaign without [[gate]] rules.
#
# ---
# apiVersion: batch/v1
# kind: Job
# metadata:
#   name: adaptmc-smoke-gate
# spec:
#   backoffLimit: 0
#   template:
#     spec:
#       restartPolicy: Never
#       containers:
#         - name: adaptmc
#           image: registry.example.com/adaptmc:latest   # CHANGE: as above
#           command: ["sh", "-c"]
#           args:
#             - |
#               set -e
#               dir=/results/smoke-1
#               adaptmc status "$dir"
#               adaptmc merge "$dir"
#               adaptmc gate "$dir" --junit "$dir/gate.xml"
#           volumeMounts:
#             - name: campaigns
#               mountPath: /campaigns
#               readOnly: true
#             - name: results
#               mountPath: /results
#       volumes:
#         - name: campaigns
#           configMap:
#             name: adaptmc-campaigns
#         - name: results
#           persistentVolumeClaim:
#             claimName: adaptmc-results
