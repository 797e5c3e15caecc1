# Every path derives from the project root: UWPOSE_ROOT, else the clone (the folder
# holding conf/ and src/, whatever the working directory), else, for an installed
# package, the working directory (docs/architecture.md, "Where the configs come from").
# Override any of them on the command line.
root_dir: ${uwpose_root:}
data_dir: ${paths.root_dir}/data
normalised_dir: ${paths.data_dir}/normalised
models_dir: ${paths.root_dir}/models
reports_dir: ${paths.root_dir}/reports
log_dir: ${paths.root_dir}/logs
