"""What `real-mini bench` records about the machine it measured on."""


def test_the_benchmarks_record_the_cpu_model_and_its_instruction_sets(tmp_path):
    from real_mini.bench.measure import cpu

    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t: AMD EPYC 9R14\n"
                    "flags\t\t: fpu sse2 avx2 avx512f avx512_bf16 avx512vl\n\n")
    assert cpu(info) == {"model": "AMD EPYC 9R14", "flags": ["avx2", "avx512f", "avx512_bf16"]}
    assert cpu(tmp_path / "missing")["flags"] == []
