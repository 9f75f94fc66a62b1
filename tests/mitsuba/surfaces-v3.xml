<?xml version="1.0"?>
<!-- A Mitsuba 3 scene of the lights and surfaces users' scenes have: an HDR environment
     map and a sun-like directional light, a checkerboard roughplastic floor, a gold
     roughconductor, a smooth OBJ sphere (shaded by its vertex normals) of frosted glass
     (roughdielectric), a plastic textured by a PNG bitmap (scaled by to_uv), and fog in a
     cube around them. tests/mitsuba.rs reads it and renders it with path, the beam
     estimate and the conventional march. -->
<scene version="3.0.0">
    <path value="assets"/>
    <integrator type="volpath">
        <integer name="max_depth" value="5"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world">
            <lookat origin="0, 1.5, -4" target="0, 0.4, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="4"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="32"/>
            <integer name="height" value="24"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <emitter type="envmap">
        <string name="filename" value="sky.pfm"/>
        <float name="scale" value="0.8"/>
    </emitter>
    <emitter type="directional">
        <vector name="direction" x="0.4" y="-1" z="0.5"/>
        <rgb name="irradiance" value="2.5, 2.3, 2.0"/>
    </emitter>
    <texture type="bitmap" id="planks">
        <string name="filename" value="planks.png"/>
        <transform name="to_uv">
            <scale x="3" y="3"/>
        </transform>
    </texture>
    <medium type="homogeneous" id="fog">
        <float name="sigma_t" value="0.15"/>
        <float name="albedo" value="0.9"/>
    </medium>
    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="3"/>
        </transform>
        <bsdf type="roughplastic">
            <texture type="checkerboard" name="diffuse_reflectance">
                <rgb name="color0" value="0.7, 0.7, 0.65"/>
                <rgb name="color1" value="0.2, 0.25, 0.3"/>
                <transform name="to_uv">
                    <scale x="6" y="6"/>
                </transform>
            </texture>
            <float name="alpha" value="0.2"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-0.9" y="0.45" z="0.2"/>
        <float name="radius" value="0.45"/>
        <bsdf type="roughconductor">
            <string name="material" value="Au"/>
            <string name="distribution" value="ggx"/>
            <float name="alpha" value="0.15"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.1" y="0.4" z="-0.5"/>
        <float name="radius" value="0.4"/>
        <bsdf type="twosided">
            <bsdf type="plastic">
                <ref name="diffuse_reflectance" id="planks"/>
            </bsdf>
        </bsdf>
    </shape>
    <shape type="obj">
        <string name="filename" value="ball.obj"/>
        <transform name="to_world">
            <scale value="0.45"/>
            <translate x="1.0" y="0.45" z="0.3"/>
        </transform>
        <bsdf type="roughdielectric">
            <float name="int_ior" value="1.5"/>
            <float name="alpha" value="0.1"/>
        </bsdf>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="3" y="1.5" z="3"/>
            <translate y="1.5"/>
        </transform>
        <bsdf type="null"/>
        <ref name="interior" id="fog"/>
    </shape>
</scene>
