"""The distribution installs only the `kinorrt` import name: the generator and the bundled
artifacts are `kinorrt.codegen` and `kinorrt.generated` (package-dir), not top-level names."""
import subprocess
import sys


def test_only_the_kinorrt_import_name_is_installed(tmp_path):
    code = ("import importlib.util as u\n"
            "print(u.find_spec('codegen') is None, u.find_spec('generated') is None,\n"
            "      u.find_spec('kinorrt.codegen') is not None,\n"
            "      u.find_spec('kinorrt.generated') is not None)\n"
            "from kinorrt.steering import artifacts\n"
            "print((artifacts.GENERATED / 'double_integrator_2d' / 'manifest.json').is_file())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, check=True)     # outside the repository
    assert out.stdout.split() == ["True"] * 5, out.stdout + out.stderr
