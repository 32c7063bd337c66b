from socnav_agents.common.checkpoints import PRETRAINED_DIR
from socnav_agents.sarl.pretrained import load_sarl, save_pretrained


def test_bundled_sarl_saves_back_byte_for_byte(tmp_path):
    for stem in ("sarl", "sarl-obs"):
        if not (PRETRAINED_DIR / f"{stem}.json").exists():
            continue
        model = load_sarl(PRETRAINED_DIR / stem)
        save_pretrained(model, tmp_path / stem, record=model.pretrained_record)
        for suffix in (".json", ".safetensors"):
            got = (tmp_path / stem).with_suffix(suffix).read_bytes()
            assert got == (PRETRAINED_DIR / stem).with_suffix(suffix).read_bytes(), (stem, suffix)
