"""The pure layers import without Blender: the core, the inference session, training and evaluation."""

import subprocess
import sys


def test_core_inference_evaluation_and_the_bvh_batch_never_import_bpy(tmp_path, cmu_dir):
    code = (
        "import sys, pkgutil, importlib, eld_blender.core as core\n"
        "for m in pkgutil.iter_modules(core.__path__): importlib.import_module('eld_blender.core.' + m.name)\n"
        "import eld_blender.inference, model_export.evaluate\n"
        "from eld_blender.inference import load_model; load_model('eld')\n"
        "from pathlib import Path; from eld_blender.batch import Options, process_file\n"
        f"record = process_file(Path({str(cmu_dir / '02_01.bvh')!r}), Path({str(tmp_path / 'o.bvh')!r}), Options())\n"
        "assert record['status'] == 'ok', record\n"
        "print(sorted(m for m in sys.modules if m == 'bpy' or m.startswith('bpy.')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
