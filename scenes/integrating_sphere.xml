<?xml version="1.0" encoding="utf-8"?>
<!-- Integrating sphere: the furnace that teaches indirect light - the indirect fraction equals rho.
     A diffuse sphere of albedo rho seen from inside, with a point light at its centre. Every
     point of the wall is at the same distance from the light and faces it, so the direct
     irradiance E0 = I/R^2 is uniform; and a closed sphere with uniform radiosity B sends
     irradiance B to every point of itself. So each bounce keeps the light uniform and
     multiplies it by rho: a path with k scattering vertices carries (1 - rho) rho^(k-1) of the
     light that reaches the camera, the radiance is L = rho E0 / (pi (1 - rho)), and the
     indirect fraction (everything after the first bounce) is exactly rho. `local` shows the
     uniform direct light rho E0 / pi and nothing else; `global` is the same uniform image,
     1 / (1 - rho) times brighter. The image is flat by design: the only thing that changes
     with rho is how much of the light is interreflection, which a sweep over rho measures
     (the README's "Sweeps"). It is also the one scene where a constant ambient term
     is exactly right: the best ambient is rho E0 / (pi (1 - rho)) in every channel.

     Parameters: res, spp, rho (the wall's albedo, 0..1), intensity (the point light's),
     ambient (local_phong's I_a, 0: the local model misses all indirect light).
     The sphere has radius 1; its normals are flipped to face inward, because Mitsuba's
     diffuse BSDF reflects on the front side only.
-->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="64"/>
    <default name="rho" value="0.5"/>
    <default name="intensity" value="0.8"/>
    <default name="ambient" value="0"/>

    <integrator type="local_phong">
        <string name="form" value="physical"/>
        <rgb name="ambient" value="$ambient"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="70"/>
        <string name="fov_axis" value="smaller"/>
        <transform name="to_world">
            <lookat origin="0, 0, 0.3" target="0, 0, -1" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
        </film>
    </sensor>

    <emitter type="point" id="light">
        <point name="position" x="0" y="0" z="0"/>
        <rgb name="intensity" value="$intensity"/>
    </emitter>

    <shape type="sphere" id="wall">
        <point name="center" x="0" y="0" z="0"/>
        <float name="radius" value="1"/>
        <boolean name="flip_normals" value="true"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="$rho"/>
        </bsdf>
    </shape>
</scene>
