# A sharded embedmatch-prep run as a Kubernetes Indexed Job: pod K of N runs
# `embedmatch-prep --shard K/N` into one ReadWriteMany volume, and the finish Job
# (below the ---) writes region.json once the first Job has completed:
#
#   kubectl apply -f prep-indexed-job.yaml          # both Jobs; finish waits itself
#   kubectl wait --for=condition=complete job/embedmatch-prep-finish --timeout=48h
#
# Edit the image, the volume claims, N (completions, and the /8 in the command)
# and the rasters. See docs/SHARDED_PREP.md. Not run in this repository's tests:
# they bring up Slurm only.
apiVersion: batch/v1
kind: Job
metadata:
  name: embedmatch-prep
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 3
  maxFailedIndexes: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: prep
          image: registry.example.org/embedmatch:latest
          # JOB_COMPLETION_INDEX is 0..completions-1, as --shard counts.
          command: ["/bin/sh", "-c"]
          args:
            - >-
              exec embedmatch-prep /imagery/*.tif
              --out /region/province
              --shard "${JOB_COMPLETION_INDEX}/8" --resume
          env:
            - name: RAYON_NUM_THREADS
              value: "8"
          resources:
            requests: { cpu: "8", memory: 4Gi }
            limits: { memory: 8Gi }
          volumeMounts:
            - { name: imagery, mountPath: /imagery, readOnly: true }
            - { name: region, mountPath: /region }
      volumes:
        - name: imagery
          persistentVolumeClaim: { claimName: embedmatch-imagery, readOnly: true }
        - name: region
          persistentVolumeClaim: { claimName: embedmatch-region }
---
apiVersion: batch/v1
kind: Job
metadata:
  name: embedmatch-prep-finish
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: finish
          image: registry.example.org/embedmatch:latest
          # Until every shard has recorded itself, --finish names the missing
          # ones, writes nothing and exits 75: wait and try again. Any other
          # failure (a shard that disagrees with the plan) ends the Job.
          command: ["/bin/sh", "-c"]
          args:
            - >-
              until embedmatch-prep --finish /region/province;
              do [ $? -eq 75 ] || exit 1; sleep 300; done
          volumeMounts:
            - { name: region, mountPath: /region }
      volumes:
        - name: region
          persistentVolumeClaim: { claimName: embedmatch-region }
