sedloss_add_test(sedloss_test_metrics test_metrics.cpp test_accumulator.cpp test_density_buckets.cpp
                 LABELS metrics)
