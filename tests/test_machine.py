"""omnistair.machine: the CPU, ISA and versions recorded with every benchmark."""

from omnistair.machine import cpu_flags, cpu_model, machine_info, machine_label, vector_isa

INTEL = """processor\t: 0
vendor_id\t: GenuineIntel
model name\t: Intel(R) Xeon(R) Platinum 8375C CPU @ 2.90GHz
flags\t\t: fpu sse sse2 sse4_2 avx avx2 fma avx512f avx512bw avx512vl
"""
AMD = """processor\t: 0
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse sse2 sse4_2 avx avx2 fma
"""


def test_cpuinfo_parsing_names_the_model_and_the_widest_isa():
  assert cpu_model(INTEL).startswith("Intel(R) Xeon(R) Platinum 8375C")
  assert cpu_model(AMD) == "AMD EPYC 7B13"
  assert vector_isa(cpu_flags(INTEL)) == "avx512"
  assert vector_isa(cpu_flags(AMD)) == "avx2"
  assert vector_isa({"sse", "sse2"}) == "sse"
  assert vector_isa(set()) == "none"
  assert cpu_flags("no flags here") == set()


def test_machine_info_has_every_key_a_benchmark_records():
  info = machine_info(threads=1)
  assert set(info) >= {"cpu_model", "vector_isa", "avx512", "threads", "logical_cores", "libraries"}
  assert info["threads"] == 1 and isinstance(info["avx512"], bool)
  assert info["libraries"]["numpy"]  # installed in every omnistair environment
  label = machine_label(info)
  assert info["cpu_model"] in label and "1 thread)" in label
