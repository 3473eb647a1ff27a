<?xml version="1.0" encoding="utf-8"?>
<!-- corpus: a point light and no shapes at all. -->
<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0, 1.6, 3.2" target="0, 0.3, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="16"/><integer name="height" value="16"/>
        </film>
    </sensor>
    <emitter type="point" id="light">
        <point name="position" x="0.6" y="2.2" z="1.2"/>
        <rgb name="intensity" value="6"/>
    </emitter>
</scene>
