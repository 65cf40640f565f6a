"""Procedural BTFs: material textures (:mod:`.materials`), a reflectance renderer
streaming them into stores (:mod:`.generator`) and labelled databases of them
(:mod:`.database`)."""
