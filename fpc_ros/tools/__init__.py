"""fpc_ros.tools: console programs (replay, record, evaluate, bench_node, results_doc): thin mains over the
library, above every other package; they may use ros/, eval/, datasets/ and core/."""
