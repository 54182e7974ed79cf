# Any scheduler through snakemake-executor-plugin-cluster-generic: replace submit.sh with your submit command
# (qsub, bsub, ...). As shipped, submit.sh starts each job as a separate local background process, which is
# how the test suite proves that the workflow runs unchanged under a cluster-style executor:
#   snakemake --workflow-profile workflow/profiles/cluster-generic all
executor: cluster-generic
cluster-generic-submit-cmd: "workflow/profiles/cluster-generic/submit.sh"
jobs: 2
latency-wait: 30
