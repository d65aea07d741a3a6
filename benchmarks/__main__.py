"""``python -m benchmarks``: every benchmark, one after the other (the soaks and the RL recipe,
which run for an hour, and the quick report with a slow law, ``bench_report_slow``, are their own
commands: ``docs/benchmarks.md``)."""

from benchmarks import (
    bench_batch,
    bench_calibrate,
    bench_delay_search,
    bench_gym,
    bench_loop,
    bench_monte_carlo,
    bench_plugin,
    bench_rail,
    bench_sil,
    bench_startup,
    bench_sweep,
)

if __name__ == "__main__":
    for bench in (
        bench_plugin,
        bench_loop,
        bench_sweep,
        bench_calibrate,
        bench_startup,
        bench_sil,
        bench_gym,
        bench_rail,
        bench_delay_search,
    ):
        bench.main()
        print()
    bench_batch.main([])
    print()
    bench_monte_carlo.main([])
    print()
    bench_monte_carlo.main(["--report"])
