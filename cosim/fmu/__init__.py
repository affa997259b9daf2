"""The FMUs as files: the interface generated from each model.toml (interface; its FMI 3.0
descriptions: description3), the C compiler runner (compiler), the build of the FMI 2.0 and
FMI 3.0 FMUs (build), the one FMU folder and its lock (store), and the conformance report of
built FMUs (validate, its checks in checks/)."""
