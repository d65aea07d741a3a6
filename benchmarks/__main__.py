"""``python -m benchmarks``: every benchmark, one after the other."""

from benchmarks import bench_calibrate, bench_loop, bench_plugin, bench_sil, bench_startup, bench_sweep

if __name__ == "__main__":
    bench_plugin.main()
    print()
    bench_loop.main()
    print()
    bench_sweep.main()
    print()
    bench_calibrate.main()
    print()
    bench_startup.main()
    print()
    bench_sil.main()
