"""The checks of `cosim validate`, one module per part of an FMU; each adds PASS, FAIL or SKIP
lines to a Report (report): the archive (archive), modelDescription.xml (description), the
binaries' dependencies and exports (binaries), documentation/ (documentation), runtime rules
through the binary (runtime), and the shipped sources compiled the way a tool does (sources).
l1_pneumatic_cosim.fmu.validate runs them in that order."""
